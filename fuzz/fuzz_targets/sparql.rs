//! `asmkb query` on arbitrary text: the nesting and length pre-scan, oxigraph's parser
//! and, for a query that parses, its evaluation over a small KB within a time and row
//! limit, the results written as JSON to memory. Every error is rendered as the CLI
//! renders it.
#![no_main]

use std::sync::OnceLock;
use std::time::Duration;

use asmkb::diag::Diagnostic;
use asmkb::kb::{KbSources, KnowledgeBase, QueryFormat, QueryLimits};
use libfuzzer_sys::fuzz_target;

/// The shipped ontology alone (small, so that an evaluation is quick), loaded once.
fn kb() -> &'static KnowledgeBase {
    static KB: OnceLock<KnowledgeBase> = OnceLock::new();
    KB.get_or_init(|| {
        let home = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut s = KbSources::new(home.clone());
        s.shipped = false;
        s.extra = vec![home.join("ontology")];
        KnowledgeBase::load(&s).expect("the ontology loads").0
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Err(e) = asmkb::kb::query_stream::check_shape(text) {
        let _ = Diagnostic::from(&e).to_string();
        return;
    }
    let limits = QueryLimits {
        timeout: Duration::from_secs(2),
        max_rows: 1000,
        max_memory: 512 << 20,
        exit_when_stuck: None,
    };
    for format in [QueryFormat::Json, QueryFormat::Table] {
        let mut out = Vec::new();
        match kb().query_streamed(text, format, &limits, &mut out) {
            Ok(_) => {
                if format == QueryFormat::Json {
                    // a result stopped by a limit is still a whole document
                    let s = String::from_utf8(out).expect("UTF-8 output");
                    if !s.trim().is_empty() && !s.starts_with("true") && !s.starts_with("false") {
                        let _: serde_json::Value = serde_json::from_str(&s)
                            .unwrap_or_else(|e| panic!("not JSON: {e}\n{s}"));
                    }
                }
            }
            Err(e) => {
                let _ = Diagnostic::from(&e).to_string();
                break;
            }
        }
    }
});
