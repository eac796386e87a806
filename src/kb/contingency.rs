//! Classifying contingencies and choosing repairs by rules (`rules/contingency.dl`),
//! over the KB's fault catalog and repair library: the [`Decide`] implementation the
//! contingency engine calls.
//!
//! To answer within a control cycle, the reasoner does not re-materialize the whole
//! KB per contingency: at construction it copies the facts the contingency rules read
//! (catalog, repair library, reversibility of the mission's attachments) out of the
//! materialized model into a small base and compiles the contingency rules over it
//! once ([`rules::Prepared`]: predicate numbering, compiled rules, sorted base tables,
//! stratum plans); each decision adds only the record's facts and evaluates. Decisions
//! are deterministic, so they are memoized by observation.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use serde_json::Value;

use super::{KnowledgeBase, local_name};
use crate::contingency::faults::{FaultArg, FaultCatalog, FaultKind, Persistence};
use crate::contingency::{Decide, Decision, Observation, Symptom};
use crate::diag::Diagnostic;
use crate::rules::{self, Database, Limits, Model, Origin, Pred, Prepared, Program, Source, Term};
use crate::vocab;

/// The IRI predicates whose facts the contingency rules read.
const READS: &[&str] = &[
    "suggestsLevel",
    "persistence",
    "allowsReturnToPi",
    "needsKnowledge",
    "repairs",
    "ladderRung",
    "cost",
    "maxAttempts",
    "precondition",
    "faultName",
    "btPattern",
    "missingKnowledge",
    "minTrials",
];

/// The types each mission part may turn out to be (`asm:mayTurnOutToBe`, derived by
/// `rules/substitution.dl` from the catalog's look-alike types), by part id, each
/// list in name order: the part substitutions the contingency engine prepares for.
pub fn look_alike_types(model: &Model) -> BTreeMap<String, Vec<String>> {
    let mut out: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for row in model.facts(&Pred::iri(&vocab::asm("mayTurnOutToBe"))) {
        if let [Term::Iri(part), Term::Iri(ty)] = &row[..] {
            out.entry(local_name(part).to_string())
                .or_default()
                .push(local_name(ty).to_string());
        }
    }
    for types in out.values_mut() {
        types.sort();
        types.dedup();
    }
    out
}

/// The objects of one subject's facts of one predicate, each with its origin.
type Values = Vec<(Term, Option<Origin>)>;

/// The fault kinds the KB declares (every subject with an `asm:faultName`), read from
/// the model: where each strikes, its symptom, cause, effects, persistence, what clears
/// it and its weight in the random mix. A malformed value is a diagnostic at its line.
pub fn fault_catalog(model: &Model) -> Result<FaultCatalog, Vec<Diagnostic>> {
    let p = |l: &str| Pred::iri(&vocab::asm(l));
    let mut diags = Vec::new();
    // predicate -> subject -> values (with the fact's origin)
    let mut by: HashMap<&str, HashMap<Term, Values>> = HashMap::new();
    for local in [
        "faultName",
        "symptom",
        "occursInSkill",
        "strikesLeaf",
        "persistence",
        "clearedBy",
        "clearProbability",
        "mixWeight",
        "skipsEffects",
        "causeAdds",
        "causeDeletes",
        "causeContext",
        "faultArgument",
        "subjectPort",
        "cause",
    ] {
        let pred = p(local);
        let m = by.entry(local).or_default();
        for row in model.facts(&pred) {
            let o = model.origin(&pred, &row);
            m.entry(row[0].clone())
                .or_default()
                .push((row[1].clone(), o));
        }
    }
    let at = |o: &Option<Origin>| {
        o.as_ref().map(|o| match o.line {
            Some(l) => crate::diag::Location::new(&o.file, l, 1),
            None => crate::diag::Location::file_only(&o.file),
        })
    };
    let empty = HashMap::new();
    let get = |k: &str| by.get(k).unwrap_or(&empty);
    let mut kinds = Vec::new();
    let mut names: Vec<(&Term, &Values)> = get("faultName").iter().collect();
    names.sort_by(|a, b| a.1[0].0.cmp(&b.1[0].0));
    for (subject, name) in names {
        let Term::Str(n) = &name[0].0 else {
            diags.push(
                Diagnostic::error("bad-fault-kind", "asm:faultName is not a string")
                    .at_opt(at(&name[0].1)),
            );
            continue;
        };
        let vals = |k: &str| get(k).get(subject).map(Vec::as_slice).unwrap_or(&[]);
        let strs = |k: &str| -> Vec<String> {
            let mut v: Vec<String> = vals(k)
                .iter()
                .filter_map(|(t, _)| match t {
                    Term::Str(s) => Some(s.to_string()),
                    _ => None,
                })
                .collect();
            v.sort();
            v
        };
        let iri = |k: &str| {
            vals(k).first().and_then(|(t, o)| match t {
                Term::Iri(i) => Some((local_name(i).to_string(), o.clone())),
                _ => None,
            })
        };
        let num = |k: &str, default: f64, diags: &mut Vec<Diagnostic>| -> f64 {
            match vals(k).first() {
                None => default,
                Some((Term::Dec(d), _)) if (0.0..=1e6).contains(&d.get()) => d.get(),
                Some((Term::Int(i), _)) if *i >= 0 => *i as f64,
                Some((t, o)) => {
                    diags.push(
                        Diagnostic::error(
                            "bad-fault-kind",
                            format!("fault `{n}`: asm:{k} {t:?} is not a non-negative number"),
                        )
                        .at_opt(at(o)),
                    );
                    default
                }
            }
        };
        let symptom = match iri("symptom") {
            Some((s, _)) if s == "actionFailure" => Symptom::ActionFailure,
            Some((s, _)) if s == "conditionFailure" => Symptom::ConditionFailure,
            Some((s, _)) if s == "stateDeviation" => Symptom::StateDeviation,
            Some((s, _)) if s == "platformFault" => Symptom::PlatformFault,
            other => {
                diags.push(
                    Diagnostic::error(
                        "bad-fault-kind",
                        format!(
                            "fault `{n}`: asm:symptom {} is not one of asm:actionFailure, asm:conditionFailure, asm:stateDeviation, asm:platformFault",
                            other.as_ref().map(|o| o.0.as_str()).unwrap_or("(missing)")
                        ),
                    )
                    .at_opt(other.as_ref().and_then(|o| at(&o.1)).or_else(|| at(&name[0].1))),
                );
                continue;
            }
        };
        let persistence = match iri("persistence") {
            None => Persistence::Once,
            Some((s, _)) if s == "once" => Persistence::Once,
            Some((s, _)) if s == "untilCleared" => Persistence::UntilCleared,
            Some((s, _)) if s == "permanent" => Persistence::Permanent,
            Some((s, o)) => {
                diags.push(
                    Diagnostic::error(
                        "bad-fault-kind",
                        format!("fault `{n}`: asm:persistence asm:{s} is not asm:once, asm:untilCleared or asm:permanent"),
                    )
                    .at_opt(at(&o)),
                );
                continue;
            }
        };
        let lits = |k: &str, diags: &mut Vec<Diagnostic>| -> Vec<crate::logic::Literal> {
            let mut out = Vec::new();
            for (t, o) in vals(k) {
                let Term::Str(text) = t else { continue };
                match crate::logic::parse_clause(text) {
                    Ok(c) if c.0.len() == 1 && !c.0[0].negated => out.push(c.0[0].clone()),
                    Ok(_) => diags.push(
                        Diagnostic::error(
                            "bad-fault-kind",
                            format!(
                                "fault `{n}`: asm:{k} \"{text}\" must be one atom (no `|`, no `!`)"
                            ),
                        )
                        .at_opt(at(o)),
                    ),
                    Err(e) => diags.push(
                        Diagnostic::error("bad-fault-kind", format!("fault `{n}`: asm:{k}: {e}"))
                            .at_opt(at(o)),
                    ),
                }
            }
            out.sort();
            out
        };
        let arg = match strs("faultArgument").first().map(String::as_str) {
            None | Some("count") => FaultArg::Count,
            Some("type") => FaultArg::Type,
            Some(other) => {
                diags.push(
                    Diagnostic::error(
                        "bad-fault-kind",
                        format!("fault `{n}`: asm:faultArgument \"{other}\" is not \"count\" or \"type\""),
                    )
                    .at_opt(vals("faultArgument").first().and_then(|v| at(&v.1))),
                );
                FaultArg::Count
            }
        };
        let leaves = strs("strikesLeaf");
        if leaves.is_empty() && symptom != Symptom::StateDeviation {
            diags.push(
                Diagnostic::error(
                    "bad-fault-kind",
                    format!("fault `{n}` strikes nothing: it has no asm:strikesLeaf"),
                )
                .at_opt(at(&name[0].1))
                .hint("name the behavior-tree node it strikes, e.g. asm:strikesLeaf \"Grasp\""),
            );
        }
        kinds.push(FaultKind {
            name: n.to_string(),
            symptom,
            skill: iri("occursInSkill").map(|s| s.0),
            leaves,
            persistence,
            cleared_by: strs("clearedBy"),
            clear_probability: num("clearProbability", 1.0, &mut diags).min(1.0),
            weight: num("mixWeight", 1.0, &mut diags),
            skips_effects: matches!(vals("skipsEffects").first(), Some((Term::Bool(true), _))),
            adds: lits("causeAdds", &mut diags),
            deletes: lits("causeDeletes", &mut diags),
            context: lits("causeContext", &mut diags),
            arg,
            subject: strs("subjectPort")
                .into_iter()
                .next()
                .unwrap_or_else(|| "part".to_string()),
            cause: strs("cause").into_iter().next(),
        });
    }
    if diags.is_empty() {
        Ok(FaultCatalog::new(kinds))
    } else {
        Err(diags)
    }
}

/// A statistics row's key: (repair IRI, kind IRI, part type, cell).
type StatKey = (String, String, String, String);

/// Classification and repair choice over a fixed KB.
#[derive(Clone)]
pub struct Reasoner {
    /// The contingency rules compiled over the base facts once; each decision adds its
    /// record's facts and evaluates.
    prepared: Arc<Prepared>,
    /// fault name -> kind IRI
    kinds: HashMap<String, String>,
    mission_ns: String,
    prefixes: Vec<(String, String)>,
    memo: HashMap<String, Decision>,
    counter: usize,
    /// The cell decisions are made on (`--cell`), matched against the statistics.
    cell: String,
    /// Part id -> its type's IRI, matched against the statistics.
    part_types: HashMap<String, String>,
    /// The statistics rows, by (repair IRI, kind IRI, part type, cell): (trials,
    /// successes), to say why a learned choice was made.
    learned: Arc<HashMap<StatKey, (u64, u64)>>,
}

impl Reasoner {
    /// Prepares the reasoner from a KB whose rules are materialized in `model`.
    pub fn new(kb: &KnowledgeBase, model: &Model) -> Result<Reasoner, Vec<Diagnostic>> {
        Reasoner::learning(kb, model, &crate::episodes::stats::Learning::default())
    }

    /// [`Reasoner::new`] deciding with the statistics of past episodes (a snapshot):
    /// each row becomes a `repair_stat` fact, which `rules/contingency.dl` reads to order
    /// candidates once a row has `asm:minTrials` trials.
    pub fn learning(
        kb: &KnowledgeBase,
        model: &Model,
        learning: &crate::episodes::stats::Learning,
    ) -> Result<Reasoner, Vec<Diagnostic>> {
        let path = kb.home().join("rules").join("contingency.dl");
        let shown = "rules/contingency.dl".to_string();
        let text = super::load::read_bounded(&path, &shown, super::DEFAULT_MAX_FILE_SIZE)
            .map_err(|d| vec![d])?;
        let text = String::from_utf8_lossy(&text).into_owned();
        let program = Program::parse(&[Source::new(shown, text)])
            .map_err(|es| es.iter().map(Diagnostic::from).collect::<Vec<_>>())?;
        let mut base = Database::new();
        let mut origins: HashMap<Origin, rules::OriginId> = HashMap::new();
        let mut add = |p: &Pred, row: &[Term], o: Origin| {
            let id = *origins
                .entry(o)
                .or_insert_with_key(|o| base.add_origin(o.clone()));
            base.add(p, row, id);
        };
        for local in READS {
            let p = Pred::iri(&vocab::asm(local));
            for row in model.facts(&p) {
                let o = model.origin(&p, &row).unwrap_or(Origin {
                    file: "<derived>".into(),
                    line: None,
                });
                add(&p, &row, o);
            }
        }
        let stat = Pred::name("repair_stat");
        let mut learned = HashMap::new();
        for r in &learning.rows {
            let row = [
                Term::iri(&r.repair),
                Term::iri(&r.kind),
                Term::Str(r.part_type.as_str().into()),
                Term::Str(r.cell.as_str().into()),
                Term::Int(r.trials.min(i64::MAX as u64) as i64),
                Term::Int(r.successes.min(i64::MAX as u64) as i64),
            ];
            add(
                &stat,
                &row,
                Origin {
                    file: format!("<episodes: {}>", learning.source),
                    line: None,
                },
            );
            learned.insert(
                (
                    r.repair.clone(),
                    r.kind.clone(),
                    r.part_type.clone(),
                    r.cell.clone(),
                ),
                (r.trials, r.successes),
            );
        }
        let rev = Pred::name("reversible");
        for row in model.facts(&rev) {
            add(
                &rev,
                &row,
                Origin {
                    file: "rules/precedence.dl".into(),
                    line: None,
                },
            );
        }
        let mut kinds = HashMap::new();
        for row in model.facts(&Pred::iri(&vocab::asm("faultName"))) {
            if let (Term::Iri(k), Term::Str(name)) = (&row[0], &row[1]) {
                kinds.insert(name.to_string(), k.to_string());
            }
        }
        let mission_ns = kb
            .mission()
            .map(|m| m.namespace.clone())
            .unwrap_or_default();
        let mut prefixes: Vec<(String, String)> = kb.prefixes().to_vec();
        if !mission_ns.is_empty() {
            prefixes.push(("m".into(), mission_ns.clone()));
        }
        // the record's type is a fact of the model, though no rule reads it
        let typed = [
            (Pred::iri(vocab::RDF_TYPE), 2),
            (Pred::name("repair_stat"), 6),
            (Pred::name("record_cell"), 2),
            (Pred::name("record_part_type"), 2),
        ];
        let part_types = kb
            .mission()
            .map(|m| m.parts.iter().cloned().collect())
            .unwrap_or_default();
        let prepared =
            Prepared::new(&program, base, &typed).map_err(|e| vec![Diagnostic::from(&e)])?;
        Ok(Reasoner {
            prepared: Arc::new(prepared),
            kinds,
            mission_ns,
            prefixes,
            memo: HashMap::new(),
            counter: 0,
            cell: learning.cell.clone(),
            part_types,
            learned: Arc::new(learned),
        })
    }

    /// Fault name -> contingency kind IRI, as the catalog declares them.
    pub fn kinds(&self) -> std::collections::BTreeMap<String, String> {
        self.kinds
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }

    fn memo_key(obs: &Observation) -> String {
        format!(
            "{}|{:?}|{:?}|{:?}|{:?}",
            obs.fault, obs.symptom, obs.attempts, obs.attachments, obs.part
        )
    }

    fn evaluate(&mut self, obs: &Observation) -> Result<Decision, String> {
        let fault = obs.fault.split(':').next().unwrap_or(&obs.fault);
        let fault = fault.split('@').next().unwrap_or(fault);
        let kind = self.kinds.get(fault).cloned().ok_or_else(|| {
            let mut names: Vec<String> = self.kinds.keys().cloned().collect();
            names.sort();
            format!(
                "unknown fault `{fault}`: {}",
                crate::mission::suggest(fault, &names, "faults of the catalog")
            )
        })?;
        self.counter += 1;
        let rec = Term::iri(&format!("{}contingency-{}", self.mission_ns, self.counter));
        let mut db = self.prepared.with();
        let observed = db.add_origin(Origin {
            file: "<observation>".into(),
            line: None,
        });
        let asm = |l: &str| Term::iri(&vocab::asm(l));
        db.add_triple(
            rec.clone(),
            vocab::RDF_TYPE,
            asm("ContingencyRecord"),
            observed,
        );
        db.add_triple(
            rec.clone(),
            &vocab::asm("observedSymptom"),
            asm(obs.symptom.local_name()),
            observed,
        );
        db.add_triple(
            rec.clone(),
            &vocab::asm("diagnosedKind"),
            Term::iri(&kind),
            observed,
        );
        for a in &obs.attachments {
            db.add_triple(
                rec.clone(),
                &vocab::asm("doneAttachment"),
                Term::iri(&format!("{}{a}", self.mission_ns)),
                observed,
            );
        }
        let part_type = obs
            .part
            .as_ref()
            .and_then(|p| self.part_types.get(p))
            .cloned()
            .unwrap_or_else(|| "-".into());
        db.add(
            &Pred::name("record_cell"),
            &[rec.clone(), Term::Str(self.cell.as_str().into())],
            observed,
        );
        db.add(
            &Pred::name("record_part_type"),
            &[rec.clone(), Term::Str(part_type.as_str().into())],
            observed,
        );
        for (strategy, n) in &obs.attempts {
            db.add(
                &Pred::name("attempts"),
                &[
                    rec.clone(),
                    Term::iri(&format!("{}{strategy}", vocab::KB)),
                    Term::Int(i64::from(*n)),
                ],
                observed,
            );
        }
        let mut model = db.evaluate(&Limits::default()).map_err(|e| e.to_string())?;
        for (p, ns) in &self.prefixes {
            if model.prefixes().get(p).is_none() {
                model.prefixes_mut().insert(p, ns);
            }
        }
        let get = |p: &str| -> Option<String> {
            model
                .facts(&Pred::iri(&vocab::asm(p)))
                .into_iter()
                .find(|r| r[0] == rec)
                .and_then(|r| match &r[1] {
                    Term::Iri(i) => Some(i.to_string()),
                    _ => None,
                })
        };
        let level_iri = get("classifiedLevel");
        let order_iri = get("classifiedOrder");
        let axis_iri = get("classifiedAxis");
        let repair_iri = get("chosenRepair");
        let short = |iri: &Option<String>, suffix: &str| {
            iri.as_deref()
                .map(|i| local_name(i).trim_end_matches(suffix).to_string())
        };
        let level = short(&level_iri, "Level").unwrap_or_else(|| "unclassified".into());
        // the proof of each part of the class: level, order and axis
        let mut class = serde_json::Map::new();
        for (key, pred, iri) in [
            ("level", "classifiedLevel", &level_iri),
            ("order", "classifiedOrder", &order_iri),
            ("axis", "classifiedAxis", &axis_iri),
        ] {
            if let Some(i) = iri
                && let Some(p) =
                    model.explain(&Pred::iri(&vocab::asm(pred)), &[rec.clone(), Term::iri(i)])
            {
                class.insert(key.to_string(), p.to_json());
            }
        }
        let class_proof = if class.is_empty() {
            Value::Null
        } else {
            Value::Object(class)
        };
        let (repair_proof, rung, max_attempts, pattern, missing) = match &repair_iri {
            Some(r) => {
                let rt = Term::iri(r);
                // a choice the statistics made: its proof holds the ladder's and theirs
                let proof = model
                    .explain(&Pred::name("learned_choice"), &[rec.clone(), rt.clone()])
                    .or_else(|| {
                        model.explain(
                            &Pred::iri(&vocab::asm("chosenRepair")),
                            &[rec.clone(), rt.clone()],
                        )
                    })
                    .map(|p| p.to_json())
                    .unwrap_or(Value::Null);
                let obj = |p: &str| {
                    model
                        .facts(&Pred::iri(&vocab::asm(p)))
                        .into_iter()
                        .find(|row| row[0] == rt)
                        .map(|mut row| row.remove(1))
                };
                let int = |t: Option<Term>| match t {
                    Some(Term::Int(n)) => u32::try_from(n).ok(),
                    _ => None,
                };
                let string = |t: Option<Term>| match t {
                    Some(Term::Str(s)) => Some(s.to_string()),
                    _ => None,
                };
                (
                    proof,
                    int(obj("ladderRung")),
                    int(obj("maxAttempts")),
                    string(obj("btPattern")),
                    string(obj("missingKnowledge")),
                )
            }
            None => (Value::Null, None, None, None, None),
        };
        let mut rejected = Vec::new();
        for row in model.facts(&Pred::name("exhausted")) {
            if row[0] == rec
                && let Term::Iri(r) = &row[1]
            {
                let n = obs.attempts.get(local_name(r)).copied().unwrap_or(0);
                rejected.push((
                    local_name(r).to_string(),
                    format!("exhausted: attempted {n} time(s), asm:maxAttempts reached"),
                ));
            }
        }
        for row in model.facts(&Pred::name("excluded")) {
            if row[0] == rec
                && let Term::Iri(r) = &row[1]
            {
                rejected.push((
                    local_name(r).to_string(),
                    "its precondition (reversibility of the done attachment) does not hold".into(),
                ));
            }
        }
        let mut beaten: Vec<(String, String)> = model
            .facts(&Pred::name("beaten"))
            .into_iter()
            .filter(|row| row[0] == rec)
            .filter_map(|row| match (&row[1], &row[2]) {
                (Term::Iri(r), Term::Iri(by)) => {
                    Some((local_name(r).to_string(), local_name(by).to_string()))
                }
                _ => None,
            })
            .collect();
        let by_learning: Vec<(String, String)> = model
            .facts(&Pred::name("beaten_by_record"))
            .into_iter()
            .filter(|row| row[0] == rec)
            .filter_map(|row| match (&row[1], &row[2]) {
                (Term::Iri(r), Term::Iri(by)) => Some((r.to_string(), by.to_string())),
                _ => None,
            })
            .collect();
        beaten.sort();
        beaten.dedup_by(|a, b| a.0 == b.0);
        for (r, by) in beaten {
            let learned = by_learning
                .iter()
                .find(|(x, _)| local_name(x) == r)
                .and_then(|(x, winner)| {
                    let key = |repair: &str| {
                        (repair.to_string(), kind.clone(), part_type.clone(), self.cell.clone())
                    };
                    let (n1, s1) = *self.learned.get(&key(winner))?;
                    let (n2, s2) = *self.learned.get(&key(x))?;
                    Some(format!(
                        "chose {} over {r}: {s1} of {n1} recovered in past episodes on this cell, against {s2} of {n2}",
                        local_name(winner)
                    ))
                });
            rejected.push((
                r,
                learned.unwrap_or_else(|| {
                    format!("a lower rung or cheaper repair applies first ({by})")
                }),
            ));
        }
        rejected.sort();
        Ok(Decision {
            level,
            order: short(&order_iri, "Order"),
            axis: axis_iri.as_deref().map(|a| local_name(a).to_string()),
            repair: repair_iri.as_deref().map(|r| local_name(r).to_string()),
            rung,
            max_attempts,
            pattern,
            missing_knowledge: missing,
            rejected,
            class_proof: class_proof.into(),
            repair_proof: repair_proof.into(),
        })
    }
}

impl Decide for Reasoner {
    fn decide(&mut self, obs: &Observation) -> Result<Decision, String> {
        let key = Self::memo_key(obs);
        if let Some(d) = self.memo.get(&key) {
            return Ok(d.clone());
        }
        let d = self.evaluate(obs)?;
        self.memo.insert(key, d.clone());
        Ok(d)
    }
}
