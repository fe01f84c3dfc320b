//! `sawyer-bridge`.
fn main() {}
