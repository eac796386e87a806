//! The BehaviorTree.CPP v4 XML reader. A document it accepts must also survive
//! write -> read -> write unchanged.
#![no_main]

use asmkb::bt::xml::{read_xml, write_xml};
use asmkb::diag::Diagnostic;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        // The CLI refuses invalid UTF-8 before the reader sees it.
        return;
    };
    match read_xml(text) {
        Ok(doc) => {
            let written = write_xml(&doc);
            let again = match read_xml(&written) {
                Ok(d) => d,
                Err(e) => panic!("the written tree does not read back: {e:?}\n{written}"),
            };
            assert_eq!(
                written,
                write_xml(&again),
                "write-read-write is not the identity"
            );
        }
        Err(errors) => {
            assert!(!errors.is_empty(), "an error result without an error");
            for e in &errors {
                let _ = Diagnostic::from(e).to_string();
            }
        }
    }
});
