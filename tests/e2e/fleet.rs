//! fleet end-to-end tests.
