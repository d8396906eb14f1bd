//! Small sorts and medians for the firefly tests: sorting networks of min/max exchanges
//! only, so that they vectorise across a row and have no data-dependent branches; and the
//! frame-wide selection of one rank ([`nth_smallest`]) in parallel.

use rayon::prelude::*;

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

/// The value of rank `rank` (0 = smallest) of `values` in the order of [`f32::total_cmp`]:
/// the value `select_nth_unstable_by(rank, f32::total_cmp)` puts there, bit for bit, but
/// found with two parallel histograms of the values' 16 high and then 16 low bits (as
/// keys that sort like that order) instead of one thread's partitioning of a copy.
pub(crate) fn nth_smallest(values: &[f32], rank: usize) -> f32 {
    assert!(
        rank < values.len(),
        "rank {rank} of {} values",
        values.len()
    );
    // the bins of the high half, then the place of the rank within its bin
    let high = histogram(values, |k| Some(k >> 16));
    let (bin, rank) = locate(&high, rank);
    let low = histogram(values, |k| (k >> 16 == bin).then_some(k & 0xffff));
    let (low_bits, _) = locate(&low, rank);
    from_key((bin << 16) | low_bits)
}

/// Counts of the 2^16 bins `bin` puts each value's key into (none: not counted).
fn histogram(values: &[f32], bin: impl Fn(u32) -> Option<u32> + Sync) -> Vec<u64> {
    const BINS: usize = 1 << 16;
    values
        .par_chunks(1 << 16)
        .fold(
            || vec![0u64; BINS],
            |mut h, chunk| {
                for &v in chunk {
                    if let Some(b) = bin(key(v)) {
                        h[b as usize] += 1;
                    }
                }
                h
            },
        )
        .reduce(
            || vec![0u64; BINS],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
                a
            },
        )
}

/// The bin that holds rank `rank` of the counted values, and the rank within it.
fn locate(counts: &[u64], mut rank: usize) -> (u32, usize) {
    for (bin, &n) in counts.iter().enumerate() {
        let n = n as usize;
        if rank < n {
            return (bin as u32, rank);
        }
        rank -= n;
    }
    unreachable!("the rank is below the number of values counted")
}

/// A key whose unsigned order is [`f32::total_cmp`]'s order of the values: a negative
/// value's bits inverted, a positive one's with the sign bit set.
#[inline(always)]
fn key(v: f32) -> u32 {
    let b = v.to_bits();
    if b >> 31 == 1 {
        !b
    } else {
        b | 0x8000_0000
    }
}

/// The value of a [`key`].
fn from_key(k: u32) -> f32 {
    f32::from_bits(if k >> 31 == 1 { k & 0x7fff_ffff } else { !k })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `select_nth_unstable_by` on a copy: what [`nth_smallest`] must return.
    fn slow(values: &[f32], rank: usize) -> f32 {
        let mut v = values.to_vec();
        *v.select_nth_unstable_by(rank, f32::total_cmp).1
    }

    #[test]
    fn nth_smallest_matches_select_nth_bit_for_bit() {
        let mut x = 0x2545_f491_u32;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x
        };
        // levels as the passes make them, values sharing their high bits, both zeros,
        // infinities and NaNs of either sign, and every bit pattern
        let specials = [
            0.0,
            -0.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
            f32::MIN_POSITIVE,
            f32::MAX,
            -f32::MAX,
        ];
        let sets: Vec<Vec<f32>> = vec![
            (0..200_000)
                .map(|_| (next() % 1000) as f32 / 997.0)
                .collect(),
            (0..70_001)
                .map(|_| 1.0 + (next() % 64) as f32 * f32::EPSILON)
                .collect(),
            (0..1000).map(|i| specials[i % specials.len()]).collect(),
            (0..100_000).map(|_| f32::from_bits(next())).collect(),
            vec![3.5],
        ];
        for v in &sets {
            for rank in [0, v.len() / 3, v.len() / 2, v.len() - 1] {
                let (got, want) = (nth_smallest(v, rank), slow(v, rank));
                assert_eq!(got.to_bits(), want.to_bits(), "rank {rank} of {}", v.len());
            }
        }
    }

    #[test]
    fn keys_sort_like_total_cmp() {
        let v = [
            -f32::NAN,
            f32::NEG_INFINITY,
            -1.0,
            -0.0,
            0.0,
            1e-40,
            1.0,
            f32::INFINITY,
            f32::NAN,
        ];
        for w in v.windows(2) {
            assert!(key(w[0]) < key(w[1]), "{} {}", w[0], w[1]);
        }
        for &x in &v {
            assert_eq!(from_key(key(x)).to_bits(), x.to_bits());
        }
    }
}
