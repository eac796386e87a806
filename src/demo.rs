//! `asmkb demo`: the main job on the bundled examples. Each later pipeline stage adds
//! its step here, so the demo always shows the whole engine end to end.

use crate::cli::{Failure, KbArgs, RuleArgs, reason, resolve_home, summary_text};
use crate::kb::QueryFormat;

/// The two instructive queries of the demo (also used by the README's tour).
pub const PARTS_AND_TYPES: &str = "SELECT ?part ?type WHERE { ?part a asm:Part ; a ?type . \
     ?type rdfs:subClassOf+ asm:Part FILTER(STRSTARTS(STR(?type), STR(kb:))) } ORDER BY ?part";
pub const THREADED_HOLES: &str = "SELECT DISTINCT ?part ?type WHERE { ?part asm:inMission ?m ; a ?type . \
     ?type asm:hasFeature ?f . ?f a asm:ThreadedHole } ORDER BY ?part";

pub fn run(kb: &KbArgs) -> Result<(), Failure> {
    let home = resolve_home(kb.home.as_deref());
    let examples = [
        (
            "paper-example.yaml",
            PARTS_AND_TYPES,
            "parts and their types",
        ),
        (
            "wrs2020-belt-drive.yaml",
            THREADED_HOLES,
            "parts with a threaded hole",
        ),
    ];
    for (file, query, what) in examples {
        let path = home.join("examples").join(file);
        println!("== {} ==", path.display());
        let r = reason(kb, &RuleArgs::default(), Some(&path))?;
        let kbase = &r.kb;
        let mut summary = kbase
            .summary()
            .map_err(|e| Failure::Internal(e.to_string()))?;
        summary.rules = r.program.rule_count();
        summary.derived = r.model.stats().derived_facts;
        print!("{}", summary_text(&summary));
        println!("-- {what}:");
        let answer = kbase
            .query(query)
            .map_err(|e| Failure::Internal(e.to_string()))?;
        let table = kbase
            .format_answer(&answer, QueryFormat::Table)
            .map_err(|e| Failure::Internal(e.to_string()))?;
        print!("{table}");
        println!();
    }
    Ok(())
}
