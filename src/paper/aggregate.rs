//! Weights and the weighted power mean (docs/algorithm.md 1.5, paper §3.2).
//!
//! `α_k = β^(−d_k)`, `s_k = exp(−|p_k − c| / σ_I)`, `w_k = α_k s_k / Σ α_r s_r` and
//! `Â = (Σ w_k p_k^κ)^(1/κ)`, with κ = 0 the weighted geometric mean. The weights are
//! normalised in the log domain (subtracting the largest exponent), which is the same
//! quantity but cannot underflow to 0/0 when every `s_k` is tiny (bright linear EXR values).

use super::exp::exp_nonpositive;

/// Values below this are raised to it before a power mean with κ ≤ 0 (docs/algorithm.md 1.5).
pub const EPSILON: f64 = 1e-6;

/// |κ| below this is taken as the κ → 0 limit, the geometric mean: `x^(1/κ)` is not
/// computable in floating point that close to 0.
const KAPPA_ZERO: f64 = 1e-9;

/// log of the unnormalised weight `α_k s_k` of one neighbour: `−d·ln β` minus
/// [`photometric`] (the filter takes the first term from a table).
#[cfg(test)]
pub fn log_weight(distance: f64, ln_beta: f64, value: f64, centre: f64, sigma_i: f64) -> f64 {
    -distance * ln_beta - photometric(value, centre, sigma_i)
}

/// The photometric half of a log weight, `|p_k − c| / σ_I`, subtracted from the spatial
/// half.
#[inline]
pub fn photometric(value: f64, centre: f64, sigma_i: f64) -> f64 {
    (value - centre).abs() / sigma_i
}

/// Turns log weights into normalised weights in place (they sum to 1), with the crate's
/// own [`exp_nonpositive`] (the largest weight's exponent is 0, whose exp is exactly 1).
pub fn normalize_log_weights(w: &mut [f64]) {
    let max = w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut sum = 0.0;
    for v in w.iter_mut() {
        *v = exp_nonpositive(*v - max);
        sum += *v;
    }
    for v in w.iter_mut() {
        *v /= sum;
    }
}

/// `p` raised to `floor`: `floor` itself for −0.0 and NaN, where `f64::max` may give either
/// operand's zero (and does not give the same one in every build of a loop).
#[inline(always)]
pub fn at_least(p: f64, floor: f64) -> f64 {
    if p > floor {
        p
    } else {
        floor
    }
}

/// The weighted power mean of `values` with normalised `weights`, values clamped to ≥ 0
/// (≥ [`EPSILON`] for κ ≤ 0).
pub fn power_mean(values: &[f64], weights: &[f64], kappa: f64) -> f64 {
    debug_assert_eq!(values.len(), weights.len());
    // the geometric mean (|κ| below KAPPA_ZERO, either sign) takes logarithms: floored too
    let floor = if kappa <= 0.0 || kappa.abs() < KAPPA_ZERO {
        EPSILON
    } else {
        0.0
    };
    let clamp = |p: f64| at_least(p, floor);
    if kappa == 1.0 {
        // from −0.0, the identity of IEEE addition, as `Sum` does
        values
            .iter()
            .zip(weights)
            .fold(-0.0, |s, (&p, &w)| s + w * clamp(p))
    } else if kappa.abs() < KAPPA_ZERO {
        values
            .iter()
            .zip(weights)
            .map(|(&p, &w)| w * clamp(p).ln())
            .sum::<f64>()
            .exp()
    } else {
        let s: f64 = values
            .iter()
            .zip(weights)
            .map(|(&p, &w)| w * clamp(p).powf(kappa))
            .sum();
        if s.is_finite() && s > 0.0 {
            let m = s.powf(1.0 / kappa);
            if m.is_finite() {
                return m;
            }
        }
        scaled_power_mean(values, weights, kappa, floor)
    }
}

/// The power mean for |κ| so large, or values so extreme, that some `p^κ` overflows or all
/// underflow: `M(p) = c · M(p / c)` with c the largest value (κ > 0) or the smallest
/// (κ < 0), so that every `(p / c)^κ` is at most 1 and the one of c is 1.
fn scaled_power_mean(values: &[f64], weights: &[f64], kappa: f64, floor: f64) -> f64 {
    let clamped = values.iter().map(|&p| at_least(p, floor));
    let c = if kappa > 0.0 {
        clamped.fold(0.0, f64::max)
    } else {
        clamped.fold(f64::INFINITY, f64::min)
    };
    if c == 0.0 || !c.is_finite() {
        return c.clamp(0.0, f64::MAX);
    }
    let s: f64 = values
        .iter()
        .zip(weights)
        .map(|(&p, &w)| w * (at_least(p, floor) / c).powf(kappa))
        .sum();
    let m = c * s.powf(1.0 / kappa);
    if m.is_finite() {
        m
    } else {
        // s underflowed (the extreme value carries almost no weight): the mean lies
        // between the values, c is the nearest bound that is still finite
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9 * b.abs().max(1.0)
    }

    #[test]
    fn weights_match_the_formula() {
        // two neighbours at d = 1 and sqrt(2), beta = 2, sigma_i = 10, centre 100
        let (beta, si, c) = (2.0f64, 10.0, 100.0);
        let nb = [(1.0, 110.0), (2f64.sqrt(), 95.0)];
        let mut w: Vec<f64> = nb
            .iter()
            .map(|&(d, p)| log_weight(d, beta.ln(), p, c, si))
            .collect();
        normalize_log_weights(&mut w);
        let raw: Vec<f64> = nb
            .iter()
            .map(|&(d, p)| beta.powf(-d) * (-(p - c).abs() / si).exp())
            .collect();
        let sum: f64 = raw.iter().sum();
        for (a, r) in w.iter().zip(&raw) {
            assert!(close(*a, r / sum), "{a} vs {}", r / sum);
        }
    }

    #[test]
    fn tiny_weights_do_not_underflow() {
        let mut w = vec![-2000.0, -2001.0];
        normalize_log_weights(&mut w);
        assert!(close(w[0], 1.0 / (1.0 + (-1f64).exp())));
        assert!(close(w[0] + w[1], 1.0));
    }

    #[test]
    fn kappa_one_is_the_weighted_arithmetic_mean() {
        assert!(close(power_mean(&[10.0, 40.0], &[0.75, 0.25], 1.0), 17.5));
    }

    #[test]
    fn kappa_zero_is_the_weighted_geometric_mean() {
        // 4^0.5 * 16^0.5 = 8
        assert!(close(power_mean(&[4.0, 16.0], &[0.5, 0.5], 0.0), 8.0));
        // a zero value is raised to epsilon
        let g = power_mean(&[0.0, 1.0], &[0.5, 0.5], 0.0);
        assert!(close(g, EPSILON.sqrt()));
    }

    #[test]
    fn kappa_two_is_the_weighted_quadratic_mean() {
        // sqrt(0.5*9 + 0.5*16) = sqrt(12.5)
        assert!(close(
            power_mean(&[3.0, 4.0], &[0.5, 0.5], 2.0),
            12.5f64.sqrt()
        ));
    }

    #[test]
    fn large_kappa_and_extreme_values_stay_finite() {
        // issue 9: (3.4e38)^20 overflows, (1e-6)^-100 too; the power mean is between the
        // values
        for kappa in [20.0, 100.0, -20.0, -100.0, 1e-8, -1e-8, 5e-324, 0.5, 2.0] {
            for values in [
                [3.4e38, 1.0],
                [3.4e38, 3.4e38],
                [0.0, 1e-300],
                [1e-6, 1e30],
                [5.0, 7.0],
            ] {
                let m = power_mean(&values, &[0.5, 0.5], kappa);
                let lo = values[0]
                    .min(values[1])
                    .max(if kappa < 1e-9 { EPSILON } else { 0.0 });
                let hi = values[0].max(values[1]).max(lo);
                assert!(
                    m.is_finite() && m >= lo * (1.0 - 1e-6) && m <= hi * (1.0 + 1e-6),
                    "kappa {kappa} of {values:?}: {m}"
                );
            }
        }
        // unchanged where the direct sum is fine
        assert!(close(
            power_mean(&[3.0, 4.0], &[0.5, 0.5], 2.0),
            12.5f64.sqrt()
        ));
    }

    #[test]
    fn negative_kappa_and_clamping() {
        // harmonic: 1 / (0.5/2 + 0.5/6) = 3
        assert!(close(power_mean(&[2.0, 6.0], &[0.5, 0.5], -1.0), 3.0));
        // negative values are clamped to 0 for kappa > 0
        assert!(close(power_mean(&[-5.0, 4.0], &[0.5, 0.5], 1.0), 2.0));
    }
}
