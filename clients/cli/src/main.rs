//! `lfd`: command-line client.
fn main() {}
