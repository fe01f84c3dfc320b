//! grpc end-to-end tests.
