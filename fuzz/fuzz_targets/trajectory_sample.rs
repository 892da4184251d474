//! Fuzz target: see `tender_tools::fuzz::trajectory_sample`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    tender_tools::fuzz::trajectory_sample(data);
});
