//! The bodies of the fuzz targets (`fuzz/fuzz_targets/*.rs`, run by
//! `cargo fuzz`), one function per target. Each takes arbitrary bytes, feeds
//! them to a parser or to the request path, and panics when an invariant of
//! the service is broken:
//!
//! - the file parsers (scenario JSON, obstacles JSON, demonstration CSV)
//!   return a value or an error, never panic, and an accepted file holds
//!   finite numbers only;
//! - a protobuf request is refused with a client error (never `INTERNAL`,
//!   messages under 1 KiB) or answered with finite numbers only.
//!
//! The same functions replay the kept corpus (`fuzz/corpus/<target>/`) and
//! the found crashes (`fuzz/regressions/<target>/`) in the ordinary test
//! suite (`tests/replay.rs`), on the stable toolchain.
#![warn(missing_docs)]

mod files;
mod requests;

pub use files::{demo_csv, scenario_json};
pub use requests::{
    finite, reproduce_checked, reproduce_request, skill_messages, track_messages, train_small_skill,
};

/// The body of a fuzz target.
pub type Body = fn(&[u8]);

/// The fuzz targets, by name (the directory names under `fuzz/corpus/`),
/// with their bodies.
pub const TARGETS: [(&str, Body); 5] = [
    ("scenario_json", scenario_json),
    ("demo_csv", demo_csv),
    ("reproduce_request", reproduce_request),
    ("track_messages", track_messages),
    ("skill_messages", skill_messages),
];
