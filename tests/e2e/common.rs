//! common end-to-end tests.
