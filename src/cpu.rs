//! The instruction-set levels the filtering kernel is built for, their detection, and a
//! cap from the environment for measuring the narrower builds on a wide machine.
//!
//! Every level runs the same operations in the same order (no fused multiply-add), so the
//! output is bit for bit the same on all of them; only the number of pixels handled
//! together (the lanes of one vector register of f32) differs.

use std::sync::OnceLock;

/// Pixels handled together on every machine: one SSE2 or NEON register of f32, so that a
/// pixel group's running sums stay in registers while the kernel runs over the window.
pub(crate) const BASE_LANES: usize = 4;
/// Pixels handled together with AVX2.
pub(crate) const AVX2_LANES: usize = 8;
/// Pixels handled together with AVX-512.
pub(crate) const AVX512_LANES: usize = 16;
/// The widest group: padded planes carry this many extra columns on the right, so that a
/// group may run past the last column.
pub(crate) const MAX_LANES: usize = AVX512_LANES;

/// The environment variable that caps the level: `base`, `avx2` or `avx512` (read once;
/// any other value, or none, means no cap).
pub(crate) const CAP_VARIABLE: &str = "AWAM_MAX_ISA";

/// An instruction-set level, narrowest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Isa {
    /// 4 lanes: SSE2 on x86-64, NEON on AArch64, scalar elsewhere.
    Base,
    /// 8 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// 16 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// Every level this build knows, narrowest first.
    const KNOWN: &'static [Isa] = &[
        Isa::Base,
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2,
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512,
    ];

    /// The name [`CAP_VARIABLE`] takes.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Isa::Base => "base",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => "avx512",
        }
    }

    /// Pixels handled together at this level (for `--version`).
    #[cfg(feature = "cli")]
    pub(crate) fn lanes(self) -> usize {
        match self {
            Isa::Base => BASE_LANES,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => AVX2_LANES,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => AVX512_LANES,
        }
    }

    /// Every level this build has kernels for, narrowest first (for `--version`).
    #[cfg(feature = "cli")]
    pub(crate) fn known() -> &'static [Isa] {
        Isa::KNOWN
    }

    /// Whether this CPU runs the level.
    pub(crate) fn supported(self) -> bool {
        match self {
            Isa::Base => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
        }
    }

    /// Every level this CPU runs, narrowest first (for tests: each must give the same bits).
    pub(crate) fn all() -> Vec<Isa> {
        Isa::KNOWN
            .iter()
            .copied()
            .filter(|i| i.supported())
            .collect()
    }

    /// The widest level this CPU runs, at most the one named by `cap` (no cap if `cap`
    /// names none).
    fn widest(cap: &str) -> Isa {
        let cap = Isa::KNOWN
            .iter()
            .copied()
            .find(|i| i.name() == cap)
            .unwrap_or(Isa::Base.max(*Isa::KNOWN.last().expect("Base is known")));
        Isa::all()
            .into_iter()
            .filter(|&i| i <= cap)
            .max()
            .unwrap_or(Isa::Base)
    }

    /// The level the kernels run at: the widest this CPU runs, capped by [`CAP_VARIABLE`].
    /// Detected once per process.
    pub(crate) fn detect() -> Isa {
        static CHOSEN: OnceLock<Isa> = OnceLock::new();
        *CHOSEN.get_or_init(|| Isa::widest(&std::env::var(CAP_VARIABLE).unwrap_or_default()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_ordered_and_capped() {
        let all = Isa::all();
        assert_eq!(all[0], Isa::Base);
        assert!(all.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(Isa::widest("base"), Isa::Base);
        assert_eq!(Isa::widest(""), *all.last().unwrap());
        assert_eq!(Isa::widest("no such level"), *all.last().unwrap());
        for &level in &all {
            assert_eq!(Isa::widest(level.name()), level);
        }
    }
}
