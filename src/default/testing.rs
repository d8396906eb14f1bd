//! Test images shared by the default preset's unit tests.

/// A seeded image of `nc` planes: a smooth gradient, noise, and some bright outliers.
pub(crate) fn planes(width: usize, height: usize, nc: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut state = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    (0..nc)
        .map(|c| {
            (0..width * height)
                .map(|i| {
                    let (x, y) = ((i % width) as f32, (i / width) as f32);
                    let base = 0.2 + 0.1 * c as f32 + 0.01 * x + 0.005 * y;
                    let v = base * (0.5 + next());
                    if next() < 0.01 {
                        v * 30.0
                    } else {
                        v
                    }
                })
                .collect()
        })
        .collect()
}

/// Runs `run` on every instruction set and checks each result against a slow twin's
/// `want` (each sample within 1e-4 of the larger of |want| and `floor`), and that every
/// set gives the same bits; `what` names the case in a failure.
pub(crate) fn matches_twin_on_every_isa(
    want: &[Vec<f64>],
    floor: f64,
    what: &str,
    mut run: impl FnMut(crate::cpu::Isa) -> Vec<Vec<f32>>,
) {
    let mut first: Option<Vec<u32>> = None;
    for isa in crate::cpu::Isa::all() {
        let got = run(isa);
        for (g, s) in got.iter().zip(want) {
            for (k, (&a, &b)) in g.iter().zip(s).enumerate() {
                assert!(
                    (f64::from(a) - b).abs() <= 1e-4 * b.abs().max(floor),
                    "{isa:?}, {what} sample {k}: {a} against {b}"
                );
            }
        }
        let bits: Vec<u32> = got.iter().flatten().map(|v| v.to_bits()).collect();
        match &first {
            None => first = Some(bits),
            Some(f) => assert_eq!(&bits, f, "{isa:?}, {what}: not the same bits"),
        }
    }
}
