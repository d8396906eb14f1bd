//! Kernels of both presets, for the criterion benches in `benches/` (not part of the API:
//! hidden from the docs, and free to change with the code).

pub use crate::default::{albedo_nl_means, influence_radius, non_local, wide_pass};
pub use crate::paper::filter::reconstruct;
pub use crate::paper::firefly::replace_fireflies;
pub use crate::paper::noise::noise_mask;
