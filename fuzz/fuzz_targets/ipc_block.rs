#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| vdpg::fuzzing::field_block(data));
