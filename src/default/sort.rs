//! Small sorts and medians for the firefly tests: sorting networks of min/max exchanges
//! only, so that they vectorise across a row and have no data-dependent branches.

/// Median of up to 8 values (mean of the middle two for an even count).
pub(crate) fn median_small(v: &mut [f32]) -> f32 {
    v.sort_unstable_by(f32::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Sorts eight values with the 19-exchange optimal network (Knuth, TAOCP 5.3.4), min/max
/// only, so that it vectorises across a row.
#[inline(always)]
pub(crate) fn sort8(p: &mut [f32; 8]) {
    let mut s = |a: usize, b: usize| {
        let (lo, hi) = (p[a].min(p[b]), p[a].max(p[b]));
        p[a] = lo;
        p[b] = hi;
    };
    s(0, 2);
    s(1, 3);
    s(4, 6);
    s(5, 7);
    s(0, 4);
    s(1, 5);
    s(2, 6);
    s(3, 7);
    s(0, 1);
    s(2, 3);
    s(4, 5);
    s(6, 7);
    s(2, 4);
    s(3, 5);
    s(1, 4);
    s(3, 6);
    s(1, 2);
    s(3, 4);
    s(5, 6);
}

/// Median of a sorted slice (mean of the middle two for an even count).
pub(crate) fn sorted_median(v: &[f32]) -> f32 {
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Batcher's odd-even merge sort for 16 values (63 exchanges).
const SORT16: [(u8, u8); 63] = [
    (0, 1),
    (2, 3),
    (0, 2),
    (1, 3),
    (1, 2),
    (4, 5),
    (6, 7),
    (4, 6),
    (5, 7),
    (5, 6),
    (0, 4),
    (2, 6),
    (2, 4),
    (1, 5),
    (3, 7),
    (3, 5),
    (1, 2),
    (3, 4),
    (5, 6),
    (8, 9),
    (10, 11),
    (8, 10),
    (9, 11),
    (9, 10),
    (12, 13),
    (14, 15),
    (12, 14),
    (13, 15),
    (13, 14),
    (8, 12),
    (10, 14),
    (10, 12),
    (9, 13),
    (11, 15),
    (11, 13),
    (9, 10),
    (11, 12),
    (13, 14),
    (0, 8),
    (4, 12),
    (4, 8),
    (2, 10),
    (6, 14),
    (6, 10),
    (2, 4),
    (6, 8),
    (10, 12),
    (1, 9),
    (5, 13),
    (5, 9),
    (3, 11),
    (7, 15),
    (7, 11),
    (3, 5),
    (7, 9),
    (11, 13),
    (1, 2),
    (3, 4),
    (5, 6),
    (7, 8),
    (9, 10),
    (11, 12),
    (13, 14),
];

/// Sorts sixteen values with [`SORT16`], min/max only (no branches).
#[inline(always)]
pub(crate) fn sort16(v: &mut [f32; 16]) {
    for &(a, b) in &SORT16 {
        let (a, b) = (a as usize, b as usize);
        let (lo, hi) = (v[a].min(v[b]), v[a].max(v[b]));
        v[a] = lo;
        v[b] = hi;
    }
}
