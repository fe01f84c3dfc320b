#![no_main]
//! Fuzz target `demo_csv`: see [`lfd_fuzz_checks::demo_csv`].
libfuzzer_sys::fuzz_target!(|data: &[u8]| lfd_fuzz_checks::demo_csv(data));
