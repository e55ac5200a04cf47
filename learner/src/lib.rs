//! The learner: tabular Q-learning of the ILC learning gains (K_P, K_D), `SPEC.md` section 7.
//!
//! - [`grid`]: the state space and the 9 actions; [`reward`]: the paper's and the bounded reward.
//! - [`qlearning`]: the Q-table, epsilon-greedy training (deterministic, parallel evaluation),
//!   the greedy result, the grid search it is compared with.
//! - [`env`]: the environment trait and the in-process twin; [`live`]: the running pipeline.
//! - [`output`], [`progress`], [`process`]: files, the progress line, the learner process.

pub mod env;
pub mod grid;
pub mod live;
pub mod output;
pub mod process;
pub mod progress;
pub mod qlearning;
pub mod reward;
