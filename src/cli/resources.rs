//! What a command may use of the machine: worker threads and memory.

use crate::io;
use anyhow::anyhow;

pub(crate) fn build_pool(threads: usize) -> anyhow::Result<()> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .or_else(|e| {
            if threads == 0 {
                Ok(())
            } else {
                Err(anyhow!("can't start {threads} threads: {e}"))
            }
        })
}

/// The memory limit of a command: the flag's value, or what is available.
pub(crate) fn memory_limit(flag: Option<u64>) -> u64 {
    flag.unwrap_or_else(io::available_memory)
}
