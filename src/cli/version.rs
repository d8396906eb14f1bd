//! `awam --version`: the version, and the instruction sets this build has kernels for, the
//! ones this CPU runs and the one the filtering kernel uses here.

use crate::cpu::{Isa, CAP_VARIABLE};

/// The instructions a level stands for on this architecture.
fn instructions(isa: Isa) -> &'static str {
    match isa {
        Isa::Base if cfg!(target_arch = "x86_64") => "SSE2",
        Isa::Base if cfg!(target_arch = "aarch64") => "NEON",
        Isa::Base => "portable",
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => "AVX2",
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => "AVX-512F",
    }
}

/// `-V`: the version and the kernel's instruction set on this machine.
pub(super) fn short() -> String {
    let isa = Isa::detect();
    format!(
        "{} ({}, {})",
        env!("CARGO_PKG_VERSION"),
        isa.name(),
        std::env::consts::ARCH
    )
}

/// `--version`: [`short`], then what the build has, what this CPU runs, the cap and the
/// build's profile.
pub(super) fn long() -> String {
    let names = |levels: &mut dyn Iterator<Item = Isa>| {
        levels
            .map(|i| format!("{} ({}, {} lanes)", i.name(), instructions(i), i.lanes()))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let chosen = Isa::detect();
    let cap = match std::env::var(CAP_VARIABLE) {
        Ok(v) => format!("{CAP_VARIABLE}={v}"),
        Err(_) => format!("{CAP_VARIABLE} not set"),
    };
    format!(
        "{}\n\
         filtering kernel: {} ({}, {} pixels at a time), chosen at start-up ({cap})\n\
         kernels in this build: {}\n\
         this CPU runs: {}\n\
         every kernel gives the same bytes; only the speed differs\n\
         target: {}-{}, {} build",
        env!("CARGO_PKG_VERSION"),
        chosen.name(),
        instructions(chosen),
        chosen.lanes(),
        names(&mut Isa::known().iter().copied()),
        names(&mut Isa::all().into_iter()),
        std::env::consts::ARCH,
        std::env::consts::OS,
        if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        },
    )
}
