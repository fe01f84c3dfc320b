//! `lfd-server`: serves `lfd.v1.SkillService`.
fn main() {}
