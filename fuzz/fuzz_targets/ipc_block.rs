#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| vdpg_ipc::validate::fuzzing::field_block(data));
