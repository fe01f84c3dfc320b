//! Learning core of the skill service: demonstrations, DTW alignment, Gaussian
//! mixture models fitted by EM, model selection by BIC/AIC, and Gaussian mixture
//! regression (GMR).
//!
//! Equation numbers refer to Ogenyi, Zhou, Ju, Liu, *Adaptive Collision-Free
//! Reaching Skill Learning from Demonstration*; `docs/method.md` in the
//! repository summarises the method with the same numbers.
//!
//! This crate is pure: no I/O, no async runtime, deterministic for a given seed.
#![warn(missing_docs)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]
// The numeric kernels index several parallel flat buffers at once; index
// loops are the clearer form there.
#![allow(clippy::needless_range_loop)]

pub mod align;
pub mod consistency;
pub mod demo;
pub mod error;
mod fused;
pub mod gmm;
pub mod gmr;
mod linalg;
pub mod select;
pub mod skill;

pub use align::{AlignConfig, AlignedData, align};
pub use consistency::{DemonstrationAssessment, assess};
pub use demo::{Demonstration, benchmark_rows, validate_set};
pub use error::LearnError;
pub use gmm::{Component, FitReport, Gmm, GmmParams};
pub use gmr::{Conditional, GmrPlan, GmrScratch};
pub use select::{Criterion, CriterionScore, Selection};
pub use skill::{ComponentChoice, TrainConfig, TrainEvent, TrainedModel, TrainingReport, train};
