//! What the benches share.

use awam::Image;

/// A `w x h` frame made by mirroring `src` (so there are no seams of artificial edges).
pub fn tiled(src: &Image, w: usize, h: usize) -> Image {
    let mirror = |i: usize, n: usize| {
        let period = 2 * n;
        let j = i % period;
        if j < n {
            j
        } else {
            period - 1 - j
        }
    };
    let color = src
        .color
        .iter()
        .map(|p| {
            (0..w * h)
                .map(|i| p[mirror(i / w, src.height) * src.width + mirror(i % w, src.width)])
                .collect()
        })
        .collect();
    Image::new(w, h, color, None, src.transfer).unwrap()
}
