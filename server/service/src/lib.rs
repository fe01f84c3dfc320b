//! The `lfd.v1` gRPC skill service (issue 4).
#![warn(missing_docs)]
