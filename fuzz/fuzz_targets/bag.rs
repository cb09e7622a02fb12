//! See `soccerdata::fuzzing::bag`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| soccerdata::fuzzing::bag(data));
