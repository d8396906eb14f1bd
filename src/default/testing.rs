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
