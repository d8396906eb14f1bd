//! The exponential of the paper preset's weights, `exp(x)` for `x ≤ 0`, in plain f64
//! arithmetic: no library call, no fused multiply-add, no branch. It gives the same bits on
//! every IEEE-754 machine and in every build of the reconstruction (docs/algorithm.md 1.5
//! asks for f64 arithmetic, not for a particular library), and a loop over a few of them
//! vectorises.
//!
//! The method is fdlibm's `e_exp.c` (Sun Microsystems, 1993; its coefficients below), the
//! one most C libraries descend from: `x = k·ln 2 + r` with `|r| ≤ ln 2 / 2`, `ln 2` split
//! in two so that `k·ln2_hi` is exact; `exp(r)` by the rational approximation
//! `1 + 2r / (2 − c)`, `c = r − r²·P(r²)`, which fdlibm states is within 1 ulp; the result
//! scaled by `2^k`. Two changes make it branch-free: `k` is rounded to nearest by adding
//! 1.5·2^52 instead of by a conversion to an integer, and x below [`FLOOR`] gives 0 by a
//! select. There the library's result is subnormal (below 2.2e-308) or 0: as a weight next
//! to the largest one, which is 1, it cannot reach an f32 output (at most 2.2e-308 times
//! the largest f32, 3.4e38, is far below the smallest f32), and subnormal arithmetic costs
//! about a hundred cycles a value on x86, which a frame with extreme contrasts would meet
//! at every pixel.

/// 1/ln 2 (fdlibm's `invln2`, 0x3ff71547_652b82fe).
const INV_LN2: f64 = std::f64::consts::LOG2_E;
// ln 2 in two parts, the first with its low 21 bits zero, and the polynomial's coefficients:
// fdlibm's, bit for bit
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
const P1: f64 = f64::from_bits(0x3fc5_5555_5555_553e);
const P2: f64 = f64::from_bits(0xbf66_c16c_16be_bd93);
const P3: f64 = f64::from_bits(0x3f11_566a_af25_de2c);
const P4: f64 = f64::from_bits(0xbebb_bd41_c5d2_6bf1);
const P5: f64 = f64::from_bits(0x3e66_3769_72be_a4d0);

/// 1.5·2^52: adding it to a value of magnitude below 2^51 rounds it to an integer, which the
/// sum's low mantissa bits then hold.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// Below this every result is 0 (`exp(−708)` ≈ 3.3e-308 is still a normal number).
const FLOOR: f64 = -708.0;

/// `exp(x)` for `x ≤ 0` (and `exp(0)` is exactly 1), within about 1 ulp of the exact value;
/// 0 below [`FLOOR`] and for NaN; positive `x` are not meant (the weights' exponents are
/// never above 0).
#[inline(always)]
pub(crate) fn exp_nonpositive(x: f64) -> f64 {
    // (NaN compares false: 0 too)
    let kept = x >= FLOOR;
    let x = if kept { x } else { FLOOR };
    let t = x * INV_LN2 + ROUND;
    let kd = t - ROUND;
    // t's low bits hold kd as an integer: no float-to-int conversion (which would not
    // vectorise on every instruction set)
    let k = t.to_bits().wrapping_sub(ROUND.to_bits()) as i64;
    let hi = x - kd * LN2_HI;
    let lo = kd * LN2_LO;
    let r = hi - lo;
    let r2 = r * r;
    let c = r - r2 * (P1 + r2 * (P2 + r2 * (P3 + r2 * (P4 + r2 * P5))));
    let y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi);
    // 2^k: k ≥ −1021 here, a normal number, and so is y·2^k
    let scale = f64::from_bits(((k + 1023) as u64) << 52);
    if kept {
        y * scale
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The distance in units in the last place between two finite non-negative values.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn the_constants_are_what_they_say() {
        assert_eq!(INV_LN2.to_bits(), 0x3ff7_1547_652b_82fe);
        assert!((LN2_HI + LN2_LO - std::f64::consts::LN_2).abs() < 1e-17);
        // 21 low bits zero: k·ln2_hi is exact for any |k| below 2^21
        assert_eq!(LN2_HI.to_bits() & 0x1f_ffff, 0);
        assert!((P1 - 1.0 / 6.0).abs() < 1e-15 && (P2 + 1.0 / 360.0).abs() < 1e-12);
        assert_eq!(ROUND, 1.5 * 2f64.powi(52));
    }

    #[test]
    fn within_one_ulp_of_the_library_exp() {
        // dense near 0, where the weights are; then down to FLOOR
        let mut worst = 0;
        let mut count_off = 0;
        let mut x = 0.0f64;
        let mut n = 0u64;
        while x >= FLOOR {
            let (got, want) = (exp_nonpositive(x), x.exp());
            let d = ulps(got, want);
            worst = worst.max(d);
            count_off += u64::from(d != 0);
            n += 1;
            x -= if x > -40.0 { 1.3e-5 } else { 1.1e-3 };
        }
        // the library's exp is within about 0.5 ulp, fdlibm's within 1: the two differ by
        // at most 1 ulp, in about one value in ten (9.7% of these)
        assert!(worst <= 1, "worst {worst} ulps");
        assert!(count_off * 8 < n, "{count_off} of {n} differ");
    }

    #[test]
    fn exact_points_and_the_ends() {
        assert_eq!(exp_nonpositive(0.0).to_bits(), 1f64.to_bits());
        assert_eq!(exp_nonpositive(-0.0).to_bits(), 1f64.to_bits());
        assert_eq!(exp_nonpositive(-1.0), (-1f64).exp());
        // normal results down to FLOOR, within 1 ulp of the library's
        for x in [-700.0, -707.5, FLOOR] {
            let (got, want) = (exp_nonpositive(x), x.exp());
            assert!(
                got.is_normal() && ulps(got, want) <= 1,
                "{x}: {got:e} vs {want:e}"
            );
        }
        // below it, where the library's are subnormal or 0, and for NaN: 0
        for x in [
            -708.0001,
            -708.5,
            -745.1,
            -746.0,
            -1e300,
            f64::MIN,
            f64::NEG_INFINITY,
            f64::NAN,
        ] {
            assert_eq!(exp_nonpositive(x).to_bits(), 0, "{x}");
        }
        assert!(!(-708.5f64).exp().is_normal());
    }

    #[test]
    fn monotone_on_a_fine_grid() {
        let mut prev = exp_nonpositive(0.0);
        for i in 1..200_000 {
            let v = exp_nonpositive(-(i as f64) * 3.7e-3);
            assert!(v <= prev, "at {}", -(i as f64) * 3.7e-3);
            prev = v;
        }
    }
}
