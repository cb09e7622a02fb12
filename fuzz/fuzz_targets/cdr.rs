//! See `soccerdata::fuzzing::cdr`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| soccerdata::fuzzing::cdr(data));
