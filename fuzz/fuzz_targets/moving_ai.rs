//! Fuzz target: see `tender_tools::fuzz::moving_ai`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    tender_tools::fuzz::moving_ai(data);
});
