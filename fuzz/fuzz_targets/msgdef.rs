//! See `soccerdata::fuzzing::msgdef`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| soccerdata::fuzzing::msgdef(data));
