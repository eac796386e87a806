//! The whole `asmkb check --kb FILE` path on arbitrary Turtle: the user file is loaded
//! next to the shipped ontology and KB (parsed once per process), terms are checked,
//! shapes are checked and grounded, the shipped rules are evaluated and the summary
//! is computed.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::Duration;

use asmkb::diag::Diagnostic;
use asmkb::kb::load::Preloaded;
use asmkb::kb::reason::{RuleSources, load_rules};
use asmkb::kb::{DEFAULT_MAX_FILE_SIZE, geometry};
use asmkb::rules::{Limits, Program};
use libfuzzer_sys::fuzz_target;

struct Base {
    kb: Preloaded,
    rules: Program,
}

fn home() -> PathBuf {
    match std::env::var_os("ASMKB_HOME") {
        Some(h) => PathBuf::from(h),
        None => PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/..")),
    }
}

fn base() -> &'static Base {
    static BASE: OnceLock<Base> = OnceLock::new();
    BASE.get_or_init(|| {
        let home = home();
        let kb = Preloaded::new(&home).expect("the shipped ontology and KB load");
        let rules = load_rules(&RuleSources {
            home: home.clone(),
            shipped: true,
            extra: Vec::new(),
            max_file_size: DEFAULT_MAX_FILE_SIZE,
        })
        .expect("the shipped rules load");
        Base { kb, rules }
    })
}

fn show(diags: &[Diagnostic]) {
    for d in diags {
        let _ = d.to_string();
    }
}

fuzz_target!(|data: &[u8]| {
    let base = base();
    let mut kb = match base.kb.load_user_text("fuzz.ttl", data) {
        Ok((kb, warnings)) => {
            show(&warnings);
            kb
        }
        Err(errors) => {
            assert!(!errors.is_empty(), "an error result without an error");
            return show(&errors);
        }
    };
    let bad = geometry::check_shapes(&kb);
    show(&bad);
    if bad.iter().any(Diagnostic::is_error) {
        return;
    }
    geometry::ground(&mut kb).expect("grounding shapes fails only inside the store");
    let limits = Limits {
        max_facts: 2_000_000,
        timeout: Duration::from_secs(5),
    };
    match kb.materialize(&base.rules, &limits) {
        Ok(model) => {
            let _ = model.stats();
        }
        Err(e) => {
            let _ = format!("{e:?}");
        }
    }
    kb.summary().expect("the summary queries are valid SPARQL");
});
