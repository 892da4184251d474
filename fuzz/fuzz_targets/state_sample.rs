//! Fuzz target: see `tender_tools::fuzz::state_sample`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    tender_tools::fuzz::state_sample(data);
});
