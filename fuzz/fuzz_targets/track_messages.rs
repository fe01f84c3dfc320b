#![no_main]
//! Fuzz target `track_messages`: see [`lfd_fuzz_checks::track_messages`].
libfuzzer_sys::fuzz_target!(|data: &[u8]| lfd_fuzz_checks::track_messages(data));
