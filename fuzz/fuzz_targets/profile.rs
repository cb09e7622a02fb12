//! See `soccerdata::fuzzing::profile`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| soccerdata::fuzzing::profile(data));
