#![no_main]
//! Fuzz target `skill_messages`: see [`lfd_fuzz_checks::skill_messages`].
libfuzzer_sys::fuzz_target!(|data: &[u8]| lfd_fuzz_checks::skill_messages(data));
