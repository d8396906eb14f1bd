//! [`filter_row`], the wide pass's [`wide::filter_row`], the albedo filter's and the
//! non-local pass's bands, and the paper preset's interior rows, built for each instruction
//! set of [`Isa`], and the calls that pick one: the crate's only `unsafe`.

use super::kernel::{filter_row, PassPlanes};
use crate::cpu::{Isa, AVX2_LANES, AVX512_LANES, BASE_LANES};
use crate::default::albedo::{self, Factors, Replicated, Scratch};
use crate::default::nonlocal::{self, Centre, Source};
use crate::default::wide::{self, Level};

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn filter_row_avx2<const N: usize, const M: usize, F: Fn(f32) -> f32>(
    p: &PassPlanes<N, M>,
    y: usize,
    out: &mut [&mut [f32]; N],
    sharp: Option<&mut [&mut [f32]; N]>,
    noisy: Option<&mut [u8]>,
    finish: &F,
) {
    filter_row::<N, M, AVX2_LANES, F>(p, y, out, sharp, noisy, finish);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn filter_row_avx512<const N: usize, const M: usize, F: Fn(f32) -> f32>(
    p: &PassPlanes<N, M>,
    y: usize,
    out: &mut [&mut [f32]; N],
    sharp: Option<&mut [&mut [f32]; N]>,
    noisy: Option<&mut [u8]>,
    finish: &F,
) {
    filter_row::<N, M, AVX512_LANES, F>(p, y, out, sharp, noisy, finish);
}

/// [`filter_row`] built for `isa`.
// The crate's one `unsafe`: calling a function built for an instruction set.
#[allow(unsafe_code)]
pub(crate) fn filter_row_on<const N: usize, const M: usize, F: Fn(f32) -> f32>(
    isa: Isa,
    p: &PassPlanes<N, M>,
    y: usize,
    out: &mut [&mut [f32]; N],
    sharp: Option<&mut [&mut [f32]; N]>,
    noisy: Option<&mut [u8]>,
    finish: &F,
) {
    match isa {
        Isa::Base => filter_row::<N, M, BASE_LANES, F>(p, y, out, sharp, noisy, finish),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            debug_assert!(std::arch::is_x86_feature_detected!("avx2"));
            // SAFETY: `Isa::Avx2` is only made when the CPU reports AVX2 (`Isa::detect`,
            // `Isa::all`), the one feature `filter_row_avx2` is built for.
            unsafe { filter_row_avx2(p, y, out, sharp, noisy, finish) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            debug_assert!(std::arch::is_x86_feature_detected!("avx512f"));
            // SAFETY: `Isa::Avx512` is only made when the CPU reports AVX-512F, the one
            // feature `filter_row_avx512` is built for.
            unsafe { filter_row_avx512(p, y, out, sharp, noisy, finish) }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn wide_row_avx2(level: &Level, y: usize, out: &mut [f32]) {
    wide::filter_row(level, y, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn wide_row_avx512(level: &Level, y: usize, out: &mut [f32]) {
    wide::filter_row(level, y, out);
}

/// [`wide::filter_row`] built for `isa`.
#[allow(unsafe_code)]
pub(crate) fn wide_row_on(isa: Isa, level: &Level, y: usize, out: &mut [f32]) {
    match isa {
        Isa::Base => wide::filter_row(level, y, out),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            debug_assert!(std::arch::is_x86_feature_detected!("avx2"));
            // SAFETY: `Isa::Avx2` is only made when the CPU reports AVX2 (`Isa::detect`,
            // `Isa::all`), the one feature `wide_row_avx2` is built for.
            unsafe { wide_row_avx2(level, y, out) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            debug_assert!(std::arch::is_x86_feature_detected!("avx512f"));
            // SAFETY: `Isa::Avx512` is only made when the CPU reports AVX-512F, the one
            // feature `wide_row_avx512` is built for.
            unsafe { wide_row_avx512(level, y, out) }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn albedo_band_avx2(
    a: &Replicated,
    factors: Factors,
    y0: usize,
    n: usize,
    scratch: &mut Scratch,
    rows: &mut [&mut [f32]],
) {
    albedo::filter_band(a, factors, y0, n, scratch, rows);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn albedo_band_avx512(
    a: &Replicated,
    factors: Factors,
    y0: usize,
    n: usize,
    scratch: &mut Scratch,
    rows: &mut [&mut [f32]],
) {
    albedo::filter_band(a, factors, y0, n, scratch, rows);
}

/// [`albedo::filter_band`] built for `isa`.
#[allow(unsafe_code)]
pub(crate) fn albedo_band_on(
    isa: Isa,
    a: &Replicated,
    factors: Factors,
    y0: usize,
    n: usize,
    scratch: &mut Scratch,
    rows: &mut [&mut [f32]],
) {
    match isa {
        Isa::Base => albedo::filter_band(a, factors, y0, n, scratch, rows),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            debug_assert!(std::arch::is_x86_feature_detected!("avx2"));
            // SAFETY: `Isa::Avx2` is only made when the CPU reports AVX2 (`Isa::detect`,
            // `Isa::all`), the one feature `albedo_band_avx2` is built for.
            unsafe { albedo_band_avx2(a, factors, y0, n, scratch, rows) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            debug_assert!(std::arch::is_x86_feature_detected!("avx512f"));
            // SAFETY: `Isa::Avx512` is only made when the CPU reports AVX-512F, the one
            // feature `albedo_band_avx512` is built for.
            unsafe { albedo_band_avx512(a, factors, y0, n, scratch, rows) }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn nonlocal_band_avx2(
    s: &Source,
    centre: &Centre,
    y0: usize,
    n: usize,
    scratch: &mut nonlocal::Scratch,
    rows: &mut [&mut [f32]],
) {
    nonlocal::filter_band(s, centre, y0, n, scratch, rows);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn nonlocal_band_avx512(
    s: &Source,
    centre: &Centre,
    y0: usize,
    n: usize,
    scratch: &mut nonlocal::Scratch,
    rows: &mut [&mut [f32]],
) {
    nonlocal::filter_band(s, centre, y0, n, scratch, rows);
}

/// [`nonlocal::filter_band`] built for `isa`.
#[allow(unsafe_code)]
pub(crate) fn nonlocal_band_on(
    isa: Isa,
    s: &Source,
    centre: &Centre,
    y0: usize,
    n: usize,
    scratch: &mut nonlocal::Scratch,
    rows: &mut [&mut [f32]],
) {
    match isa {
        Isa::Base => nonlocal::filter_band(s, centre, y0, n, scratch, rows),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => {
            debug_assert!(std::arch::is_x86_feature_detected!("avx2"));
            // SAFETY: `Isa::Avx2` is only made when the CPU reports AVX2 (`Isa::detect`,
            // `Isa::all`), the one feature `nonlocal_band_avx2` is built for.
            unsafe { nonlocal_band_avx2(s, centre, y0, n, scratch, rows) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            debug_assert!(std::arch::is_x86_feature_detected!("avx512f"));
            // SAFETY: `Isa::Avx512` is only made when the CPU reports AVX-512F, the one
            // feature `nonlocal_band_avx512` is built for.
            unsafe { nonlocal_band_avx512(s, centre, y0, n, scratch, rows) }
        }
    }
}

/// Defines `$on(isa, args…)`: `$f(args…)` built for `isa` and called on it.
macro_rules! built_for_each_isa {
    ($(#[$doc:meta])* fn $on:ident = $f:path; ($($a:ident: $t:ty),* $(,)?) -> $r:ty) => {
        $(#[$doc])*
        #[allow(unsafe_code, clippy::too_many_arguments)]
        pub(crate) fn $on(isa: Isa, $($a: $t),*) -> $r {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            fn avx2($($a: $t),*) -> $r {
                $f($($a),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            fn avx512($($a: $t),*) -> $r {
                $f($($a),*)
            }
            match isa {
                Isa::Base => $f($($a),*),
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => {
                    debug_assert!(std::arch::is_x86_feature_detected!("avx2"));
                    // SAFETY: `Isa::Avx2` is only made when the CPU reports AVX2
                    // (`Isa::detect`, `Isa::all`), the one feature `avx2` is built for.
                    unsafe { avx2($($a),*) }
                }
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => {
                    debug_assert!(std::arch::is_x86_feature_detected!("avx512f"));
                    // SAFETY: `Isa::Avx512` is only made when the CPU reports AVX-512F, the
                    // one feature `avx512` is built for.
                    unsafe { avx512($($a),*) }
                }
            }
        }
    };
}

built_for_each_isa! {
    /// [`crate::paper::firefly::interior3`] built for `isa`.
    fn firefly_interior_on = crate::paper::firefly::interior3;
    (a: &[f32], width: usize, height: usize, y: usize, k: f64, orow: &mut [f32], mrow: &mut [u8]) -> bool
}

built_for_each_isa! {
    /// [`crate::paper::noise::interior`] built for `isa`.
    fn noise_interior_on = crate::paper::noise::interior;
    (a1: &[f32], width: usize, height: usize, y: usize, m: usize, t: f64, mrow: &mut [u8]) -> bool
}

built_for_each_isa! {
    /// [`crate::paper::filter::row`] built for `isa`.
    fn reconstruct_row_on = crate::paper::filter::row;
    (
        a1: &[f32],
        noisy: &[u8],
        width: usize,
        height: usize,
        y: usize,
        p: &crate::params::Params,
        spatial: &crate::paper::filter::Spatial,
        s: &mut crate::paper::filter::Scratch,
        orow: &mut [f32],
    ) -> ()
}
