//! The rewards of an evaluation (an ILC run from zero feedforward), from its per-iteration total
//! errors E_k and settling times tau_k: the two of `SPEC.md` section 7, and two that score what a
//! user of the learned gains gets (`docs/LEARNING.md`):
//!
//! ```text
//! final:   R = w_p log10(E_0 / E_last)                         (each log10 clipped to [-3, 6])
//! outcome: R = w_p [ log10(E_0 / E_last) + mean_{k >= 1} log10(E_0 / E_k) ]
//! ```
//!
//! `final` asks for the error the learning ends at, the number a user flies with; E_0 is the
//! feedback-only iteration, the same for every gain pair of a training (its noise is the
//! evaluation's), so it ranks gains by their last error alone. `outcome` adds the area under the
//! convergence curve, which is larger the sooner the error falls: over a short evaluation it
//! prefers a law that gets low fast to one that ends lower (on the circle with three times the
//! model's inertia, (1, 0) is lowest at iteration 1 and 3.4 times (1, 0.05) at iteration 19). A
//! ratio-based reward (paper, bounded) pays for steady relative improvement, and so prefers gains
//! that improve slowly over gains that get to the floor at once.
//!
//! Both are built on the same two ratios, with their edge cases defined once here:
//! - error ratio E_{k+1} / E_k: 1 when both are 0 (nothing changed), 2 when E_k = 0 and E_{k+1} > 0;
//! - settling ratio tau_{k+1} / tau_k: 1 when both are 0 (stayed settled), 2 when it went from
//!   settled (tau_k = 0) to unsettled. A run that never settles has tau = T, a finite number.

use rlilc_contract::config::{RewardKind, Rl};

/// E_{k+1} / E_k with the edge cases defined.
pub fn error_ratio(before: f64, after: f64) -> f64 {
    ratio(before, after)
}

/// tau_{k+1} / tau_k with the edge cases defined.
pub fn settling_ratio(before: f64, after: f64) -> f64 {
    ratio(before, after)
}

fn ratio(before: f64, after: f64) -> f64 {
    match (before > 0.0, after > 0.0) {
        // A subnormal `before` can overflow the quotient; any large ratio scores as "worse"
        // alike, and an infinite one would make the paper's term NaN.
        (true, _) => (after / before).min(f64::MAX),
        (false, false) => 1.0,
        (false, true) => 2.0,
    }
}

/// One term of the paper's sum for a ratio `q` = new / old, with constants (c_improve, c_worsen):
/// eta = 1 - q; lambda = c_improve sgn(eta) (1 - eta) if eta > 0, else c_worsen sgn(eta) / (1 - eta);
/// term = lambda q. In closed form: c_improve q^2 when q < 1, 0 when q = 1, -c_worsen when q > 1.
/// (Read literally, the paper rewards a *small* improvement more than a large one; `bounded`
/// fixes that.)
pub fn paper_term(q: f64, c_improve: f64, c_worsen: f64) -> f64 {
    let eta = 1.0 - q;
    let lambda =
        if eta > 0.0 { c_improve * eta.signum() * (1.0 - eta) } else { c_worsen * sgn(eta) / (1.0 - eta) };
    lambda * q
}

/// sgn with sgn(0) = 0 (`f64::signum` gives 1 for +0).
fn sgn(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The reward of an evaluation that did not diverge. `errors` and `settling` hold E_k and tau_k
/// for k = 0..Iter-1.
pub fn reward(rl: &Rl, errors: &[f64], settling: &[f64]) -> f64 {
    assert_eq!(errors.len(), settling.len());
    match rl.reward {
        RewardKind::Outcome => return rl.precision_weight * outcome(errors),
        RewardKind::Final => return rl.precision_weight * final_reduction(errors),
        RewardKind::Paper | RewardKind::Bounded => {}
    }
    let mut total = 0.0;
    for k in 1..errors.len() {
        let q = error_ratio(errors[k - 1], errors[k]);
        let s = settling_ratio(settling[k - 1], settling[k]);
        total += match rl.reward {
            RewardKind::Paper => {
                paper_term(q, rl.paper_precision[0], rl.paper_precision[1])
                    + paper_term(s, rl.paper_stability[0], rl.paper_stability[1])
            }
            RewardKind::Bounded => {
                rl.precision_weight * (1.0 - q).clamp(-1.0, 1.0)
                    + rl.settling_weight * (1.0 - s).clamp(-1.0, 1.0)
            }
            RewardKind::Outcome | RewardKind::Final => unreachable!("scored above"),
        };
    }
    total
}

/// log10(E_0 / E_k) clipped to [-3, 6], with the ratio's edge cases (0 -> 0 is no change, x -> 0
/// the clip's top).
fn reduction(first: f64, e: f64) -> f64 {
    -(error_ratio(first, e).max(1e-300)).log10().clamp(-6.0, 3.0)
}

/// The final reward's log10 reduction at the last iteration.
fn final_reduction(errors: &[f64]) -> f64 {
    match (errors.first(), errors.last()) {
        (Some(&first), Some(&last)) if errors.len() > 1 => reduction(first, last),
        _ => 0.0,
    }
}

/// The outcome reward's bracket: the final log10 reduction plus the mean one.
fn outcome(errors: &[f64]) -> f64 {
    let Some((&first, later)) = errors.split_first() else { return 0.0 };
    if later.is_empty() {
        return 0.0;
    }
    let mean = later.iter().map(|&e| reduction(first, e)).sum::<f64>() / later.len() as f64;
    final_reduction(errors) + mean
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    fn rl(kind: RewardKind) -> Rl {
        Rl { reward: kind, ..Rl::default() }
    }

    #[test]
    fn ratio_edge_cases() {
        assert_eq!(error_ratio(2.0, 1.0), 0.5);
        assert_eq!(error_ratio(0.0, 0.0), 1.0, "zero error stays zero: no change");
        assert_eq!(error_ratio(0.0, 0.3), 2.0, "from zero to something: worse");
        assert_eq!(settling_ratio(0.0, 0.0), 1.0, "settled from the start, both times");
        assert_eq!(settling_ratio(0.0, 4.2), 2.0, "went from settled to unsettled");
        assert_eq!(settling_ratio(60.0, 60.0), 1.0, "never settling, both times");
    }

    #[test]
    fn no_change_is_worth_nothing() {
        for kind in [RewardKind::Paper, RewardKind::Bounded] {
            assert_eq!(reward(&rl(kind), &[3.0, 3.0, 3.0], &[60.0, 60.0, 60.0]), 0.0, "{kind:?}");
            assert_eq!(reward(&rl(kind), &[0.0, 0.0], &[0.0, 0.0]), 0.0, "{kind:?}: zero error throughout");
        }
    }

    #[test]
    fn paper_terms_in_closed_form() {
        assert_abs_diff_eq!(paper_term(0.5, 1.0, 0.5), 0.25, epsilon = 1e-15); // a_p q^2
        assert_abs_diff_eq!(paper_term(0.0, 1.0, 0.5), 0.0, epsilon = 1e-15); // eta = 1: perfect
        assert_eq!(paper_term(1.0, 1.0, 0.5), 0.0); // eta = 0
        assert_abs_diff_eq!(paper_term(3.0, 1.0, 0.5), -0.5, epsilon = 1e-15); // -b_p
        assert_abs_diff_eq!(paper_term(1.0001, 0.8, 0.3), -0.3, epsilon = 1e-12);
    }

    #[test]
    fn paper_reward_of_a_run() {
        // E: 10 -> 5 -> 5 -> 10; tau: 60 -> 30 -> 30 -> 0 (settled from the start at the end).
        let r = reward(&rl(RewardKind::Paper), &[10.0, 5.0, 5.0, 10.0], &[60.0, 30.0, 30.0, 0.0]);
        let want = (1.0 * 0.25 + 0.8 * 0.25) + 0.0 + (-0.5 + 0.0);
        assert_abs_diff_eq!(r, want, epsilon = 1e-12);
    }

    #[test]
    fn bounded_reward_of_a_run() {
        let r = reward(&rl(RewardKind::Bounded), &[10.0, 1.0, 50.0], &[60.0, 60.0, 10.0]);
        // k=1: 1*(1-0.1) + 0.5*0; k=2: 1*clip(1-50) = -1, 0.5*(1-1/6).
        assert_abs_diff_eq!(r, 0.9 - 1.0 + 0.5 * (1.0 - 10.0 / 60.0), epsilon = 1e-12);
        // Never settling contributes nothing; settling late to early contributes.
        assert!(reward(&rl(RewardKind::Bounded), &[1.0, 1.0], &[60.0, 2.0]) > 0.0);
        // Every term is bounded: at most Iter - 1 times (w_p + w_s) in magnitude.
        let wild = reward(&rl(RewardKind::Bounded), &[1e-9, 1e9, 0.0], &[0.0, 60.0, 0.0]);
        assert!(wild.abs() <= 2.0 * 1.5 + 1e-12);
    }

    #[test]
    fn outcome_pays_for_the_final_error_and_for_getting_there_early() {
        let r = |e: &[f64]| reward(&rl(RewardKind::Outcome), e, &vec![60.0; e.len()]);
        // 100 -> 1 at once: final 2 decades, mean 2 decades.
        assert_abs_diff_eq!(r(&[100.0, 1.0, 1.0]), 4.0, epsilon = 1e-12);
        // The same final error reached one iteration later scores less.
        assert!(r(&[100.0, 10.0, 1.0]) < r(&[100.0, 1.0, 1.0]));
        // A lower final error beats a faster but higher one.
        assert!(r(&[100.0, 10.0, 0.1]) > r(&[100.0, 1.0, 1.0]));
        // Steady improvement (what the ratio rewards pay for) is not worth more than the floor.
        assert!(r(&[100.0, 50.0, 25.0]) < r(&[100.0, 1.0, 1.0]));
        assert_eq!(r(&[3.0, 3.0, 3.0]), 0.0, "nothing learned");
        assert!(r(&[1.0, 10.0, 100.0]) < 0.0, "growing error");
        assert!(r(&[1.0, 0.0, 0.0]).is_finite() && r(&[0.0, 0.0]) == 0.0 && r(&[5e-324, 1.0]).is_finite());
    }

    #[test]
    fn final_pays_for_the_last_error_only() {
        let r = |e: &[f64]| reward(&rl(RewardKind::Final), e, &vec![60.0; e.len()]);
        assert_abs_diff_eq!(r(&[100.0, 10.0, 1.0]), 2.0, epsilon = 1e-12);
        // Fast but ending higher loses to slow but ending lower: the case `outcome` gets wrong
        // (the circle at inertia x3, (1, 0) against (1, 0.05), per-iteration errors rounded).
        let fast = [100.0, 0.99, 0.38, 0.38, 0.38];
        let slow = [100.0, 1.33, 0.14, 0.12, 0.12];
        assert!(r(&slow) > r(&fast));
        let outcome = |e: &[f64]| reward(&rl(RewardKind::Outcome), e, &vec![60.0; e.len()]);
        let (quick, late) = ([100.0, 0.99, 0.38], [100.0, 20.0, 0.3]);
        assert!(outcome(&quick) > outcome(&late) && r(&late) > r(&quick), "outcome pays for speed");
        assert_eq!(r(&[3.0, 3.0]), 0.0, "nothing learned");
        assert_eq!(r(&[3.0]), 0.0, "a single iteration learns nothing");
        assert!(r(&[1.0, 100.0]) < 0.0);
        assert_eq!(r(&[1.0, 0.0]), 6.0, "the clip's top");
    }

    #[test]
    fn a_ratio_that_overflows_stays_finite() {
        // 1 / 5e-324 is infinite; the paper's term of an infinite ratio would be 0 * inf = NaN.
        assert_eq!(error_ratio(5e-324, 1.0), f64::MAX);
        for kind in [RewardKind::Paper, RewardKind::Bounded, RewardKind::Outcome, RewardKind::Final] {
            let r = reward(&rl(kind), &[5e-324, 1.0], &[5e-324, 60.0]);
            assert!(r.is_finite(), "{kind:?}: {r}");
        }
        assert_abs_diff_eq!(paper_term(f64::MAX, 1.0, 0.5), -0.5, epsilon = 1e-15);
    }
}
