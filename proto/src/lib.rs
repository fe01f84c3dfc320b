//! Generated protobuf and gRPC types of the `lfd.v1` API.
//!
//! Conversions between these types and the domain types live in the service
//! crate (`lfd-service::convert`), the only crate that knows both.
#![allow(missing_docs, clippy::all)]

/// `lfd.v1`.
pub mod v1 {
    tonic::include_proto!("lfd.v1");
}

/// Encoded `FileDescriptorSet` of the API, for gRPC server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("lfd_descriptor");
