#![no_main]
//! Fuzz target `scenario_json`: see [`lfd_fuzz_checks::scenario_json`].
libfuzzer_sys::fuzz_target!(|data: &[u8]| lfd_fuzz_checks::scenario_json(data));
