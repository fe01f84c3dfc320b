//! sawyer end-to-end tests.
