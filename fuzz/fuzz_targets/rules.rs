//! The rule parser and checker (`Program::parse`: lexing, parsing with recovery,
//! safety, arities, stratification), and the one-fact parser of `asmkb explain`.
#![no_main]

use asmkb::diag::Diagnostic;
use asmkb::rules::{Prefixes, Program, Source, parse_fact};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    match Program::parse(&[Source::new("fuzz.dl", text.as_ref())]) {
        Ok(p) => {
            let _ = (p.rule_count(), p.fact_count(), p.strata(), p.predicates());
        }
        Err(errors) => {
            assert!(!errors.is_empty(), "an error result without an error");
            for e in &errors {
                let _ = Diagnostic::from(e).to_string();
            }
        }
    }
    if text.len() < 512 {
        if let Err(e) = parse_fact(&text, &Prefixes::new()) {
            let _ = Diagnostic::from(&e).to_string();
        }
    }
});
