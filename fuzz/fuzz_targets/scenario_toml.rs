//! Fuzz target: see `tender_tools::fuzz::scenario_toml`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    tender_tools::fuzz::scenario_toml(data);
});
