//! The mission YAML parser: any text gives a `Mission` or located diagnostics.
#![no_main]

use asmkb::diag::Diagnostic;
use asmkb::mission::parse_mission;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    match parse_mission("fuzz.yaml", &text) {
        Ok(m) => {
            let _ = format!("{m:?}");
        }
        Err(errors) => {
            assert!(!errors.is_empty(), "an error result without an error");
            for e in &errors {
                let _ = Diagnostic::from(e).to_string();
            }
        }
    }
});
