#![no_main]
//! Fuzz target `reproduce_request`: see [`lfd_fuzz_checks::reproduce_request`].
libfuzzer_sys::fuzz_target!(|data: &[u8]| lfd_fuzz_checks::reproduce_request(data));
