//! The learner: the ILC learning gains (K_P, K_D) tuned on flown evaluations, by Bayesian
//! optimisation (few flights) or the paper's tabular Q-learning (`SPEC.md` section 7).
//!
//! - [`grid`]: the gains' grid and the 9 actions; [`reward`]: the rewards of an evaluation.
//! - [`bayes`]: the Gaussian-process search; [`qlearning`]: the Q-table, epsilon-greedy training
//!   (deterministic, parallel evaluation), the greedy result, the grid search it is compared
//!   with; [`tuner`]: either of them behind one face, and how many evaluations reached the best.
//! - [`env`]: the environment trait and the in-process twin; [`live`]: the running pipeline.
//! - [`output`], [`progress`], [`process`]: files, the progress line, the learner process.

pub mod bayes;
pub mod env;
pub mod grid;
pub mod live;
pub mod output;
pub mod process;
pub mod progress;
pub mod qlearning;
pub mod reward;
#[cfg(test)]
mod test_env;
pub mod tuner;
