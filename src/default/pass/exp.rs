//! The photometric weight's `exp(−t)`, branch-free so that the filtering kernel's loop
//! vectorises, and giving the same bits on every IEEE-754 machine (plain f32 arithmetic,
//! no library calls, no fused multiply-add).

/// Where [`exp_neg`] saturates.
pub(crate) const SATURATION: f32 = 43.0;

/// `exp(−t)` for `t ≥ 0` (larger `t` saturate at `exp(−43)` ≈ 2e-19, whose square is
/// still a normal f32, so that sums of weights and squared weights never meet subnormal
/// numbers, which cost a hundred cycles each on x86), relative error below 1e-5
/// over the range (about 3e-6 from the polynomial, the rest from rounding `t·log₂e`).
/// Negative `t` are treated as 0.
#[inline(always)]
pub(crate) fn exp_neg(t: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer
    let t = t.clamp(0.0, SATURATION);
    let x = -t * LOG2E;
    let y = x + ROUND;
    let xi = y - ROUND;
    let f = x - xi; // in [-0.5, 0.5]
                    // y's low mantissa bits hold the integer xi: no float-to-int conversion, which the
                    // compiler would not vectorise (its saturating semantics need per-lane checks).
    let i = y.to_bits().wrapping_sub(ROUND.to_bits()) as i32;
    // 2^f on [-0.5, 0.5]: degree-4 polynomial fitted for the least largest relative error
    // (2.9e-6), with p(0) = 1 exactly
    let p = 1.0 + f * (0.693_124_2 + f * (0.240_241 + f * (0.055_906_31 + f * 0.009_582_8)));
    let scale = f32::from_bits(((i + 127) as u32) << 23);
    p * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_std_exp() {
        let mut worst: f32 = 0.0;
        let mut t = 0.0f32;
        while t < SATURATION {
            let e = (-t).exp();
            let rel = ((exp_neg(t) - e) / e).abs();
            worst = worst.max(rel);
            t += 0.0137;
        }
        assert!(worst < 1e-5, "worst relative error {worst}");
        assert_eq!(exp_neg(0.0), 1.0);
        assert_eq!(exp_neg(-3.0), 1.0);
        // saturated: the same tiny normal value from SATURATION on, its square normal too
        let floor = exp_neg(SATURATION);
        assert_eq!(exp_neg(1e9), floor);
        assert_eq!(exp_neg(SATURATION + 10.0), floor);
        assert!(floor < 1e-18 && (floor * floor).is_normal());
        // monotone on a fine grid
        let mut prev = 2.0;
        for i in 0..100_000 {
            let v = exp_neg(i as f32 * 1e-3);
            assert!(v <= prev);
            prev = v;
        }
    }
}
