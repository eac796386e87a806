//! Mates: which feature of each attachment's moving part joins which feature of each of
//! its passive parts.
//!
//! rules/mates.dl derives the candidates (`mate_candidate`), the ones the attachment's
//! type accepts (`mate_option`, with the rules' preference as a rank), the pairs whose
//! dimensions do not mate with the reason (`mate_miss`), and hints (`mate_hint`). This
//! module decides nothing the rules do not: it enforces capacity. Each (attachment,
//! passive part) is a *slot* that takes one option; a feature of one part takes at most
//! its `asm:mateCapacity` mates over the whole mission (a hole takes one peg). The
//! assignment is a matching over the whole mission, in file order: each slot takes its
//! best free option (lowest rank, then feature IRIs); when none is free, an augmenting
//! path moves earlier slots to other options (Kuhn's algorithm with capacities), so a
//! mission is refused only when no assignment exists. It is deterministic, and each mate
//! says why it was chosen.
//!
//! Then the checks: a type that requires mates (`asm:requiresMate`) needs one for every
//! passive part and at least one of a kind that implies the type (a screw must find a
//! threaded hole, not only clearance holes); every mate's fit must be one an applicable
//! primitive makes (`asm:handlesFit`); an attachment needs a type. Each failure is a
//! diagnostic at the attachment (or the declared mate) with what was tried and why it
//! failed, and a hint.

use std::collections::BTreeMap;

use crate::diag::{Diagnostic, Location};
use crate::fxhash::FxHashMap;
use crate::mission::FeatureRef;
use crate::rules::{Model, Pred, Term};
use crate::vocab;

use super::{KnowledgeBase, local_name};

/// The mates of a mission, by attachment id.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mates {
    by_attachment: BTreeMap<String, Vec<Mate>>,
}

/// One assigned mate.
#[derive(Debug, Clone, PartialEq)]
pub struct Mate {
    /// The moving part's id.
    pub moving_part: String,
    /// The moving part's feature (its local name).
    pub moving_feature: String,
    /// The passive part's id.
    pub passive_part: String,
    /// The passive part's feature (its local name).
    pub passive_feature: String,
    /// The mate kind's local name (`pegInHole`, `threadInHole`, ...).
    pub kind: String,
    /// The fit class's local name (`clearanceFit`, `threadFit`, ...).
    pub fit: String,
    /// The kind's and the fit class's IRIs.
    pub kind_iri: String,
    pub fit_iri: String,
    /// Why this candidate was chosen.
    pub why: String,
}

impl Mates {
    /// The mates of attachment `id`, in the order of its passive parts.
    pub fn of(&self, id: &str) -> &[Mate] {
        self.by_attachment.get(id).map_or(&[], Vec::as_slice)
    }

    /// The mate of attachment `id` with passive part `part`.
    pub fn between(&self, id: &str, part: &str) -> Option<&Mate> {
        self.of(id).iter().find(|m| m.passive_part == part)
    }

    /// How many mates were assigned.
    pub fn len(&self) -> usize {
        self.by_attachment.values().map(Vec::len).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `{"attachment": [{"moving": "pB/thread", "passive": "pC/m3", "kind", "fit", "why"}]}`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut o = serde_json::Map::new();
        for (a, ms) in &self.by_attachment {
            o.insert(a.clone(), ms.iter().map(Mate::to_json).collect());
        }
        serde_json::Value::Object(o)
    }
}

impl Mate {
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "moving": format!("{}/{}", self.moving_part, self.moving_feature),
            "passive": format!("{}/{}", self.passive_part, self.passive_feature),
            "kind": self.kind,
            "fit": self.fit,
            "why": self.why,
        })
    }
}

impl std::fmt::Display for Mate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}/{} -> {}/{} ({}, {})",
            self.moving_part,
            self.moving_feature,
            self.passive_part,
            self.passive_feature,
            words(&self.kind),
            words(&self.fit)
        )
    }
}

/// `pegInHole` -> `peg in hole`.
fn words(camel: &str) -> String {
    let mut out = String::new();
    for c in camel.chars() {
        if c.is_uppercase() {
            out.push(' ');
            out.extend(c.to_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

/// One option of a slot, as the rules derived it.
#[derive(Debug, Clone)]
struct Opt {
    mf: String,
    pf: String,
    kind: String,
    fit: String,
    rank: f64,
}

/// A feature of one part with a finite capacity.
type Resource = usize;

/// Reads the model's facts the checks need, once.
struct Facts<'m> {
    model: &'m Model,
    ns: &'m str,
}

impl<'m> Facts<'m> {
    fn asm(&self, l: &str) -> Pred {
        Pred::iri(&vocab::asm(l))
    }

    fn objects(&self, pred: &Pred, s: &str) -> Vec<&'m Term> {
        let pairs = self.model.pairs(pred);
        let Some(sid) = self.model.term_id(&Term::iri(s)) else {
            return Vec::new();
        };
        pairs.objects(sid).map(|o| self.model.term_of(o)).collect()
    }

    fn iris(&self, pred: &Pred, s: &str) -> Vec<String> {
        self.objects(pred, s)
            .into_iter()
            .filter_map(|t| match t {
                Term::Iri(i) => Some(i.to_string()),
                _ => None,
            })
            .collect()
    }

    fn num(&self, l: &str, s: &str) -> Option<f64> {
        self.objects(&self.asm(l), s)
            .into_iter()
            .find_map(|t| t.as_num().map(|n| n.as_f64()))
    }

    fn text(&self, pred: &Pred, s: &str) -> Option<String> {
        self.objects(pred, s).into_iter().find_map(|t| match t {
            Term::Str(x) => Some(x.to_string()),
            Term::LangStr { text, .. } => Some(text.to_string()),
            _ => None,
        })
    }

    fn iri(&self, id: &str) -> String {
        format!("{}{id}", self.ns)
    }

    fn id<'a>(&self, iri: &'a str) -> &'a str {
        iri.strip_prefix(self.ns).unwrap_or(local_name(iri))
    }

    fn holds(&self, l: &str, s: &str, o: &Term) -> bool {
        self.model
            .contains(&self.asm(l), &[Term::iri(s), o.clone()])
    }

    /// A feature described for a person: "through hole `l-plate-flange-hole1` Ø4.5".
    fn describe(&self, f: &str) -> String {
        let rdf_type = Pred::iri(vocab::RDF_TYPE);
        let role = self.asm("mateRole");
        let label = Pred::iri(&format!("{}label", vocab::RDFS));
        // the class that declares the role (ThroughHole, Thread, ...), else any class
        let classes = self.iris(&rdf_type, f);
        let class = classes
            .iter()
            .find(|c| !self.iris(&role, c).is_empty())
            .or(classes.first());
        let what = class
            .and_then(|c| self.text(&label, c))
            .unwrap_or_else(|| "feature".into());
        let mut dims = String::new();
        let d = self.num("diameter", f);
        let pitch = self.num("pitch", f);
        match (d, pitch) {
            (Some(d), Some(p)) => dims.push_str(&format!(" M{}x{}", fmt(d), fmt(p))),
            (Some(d), None) => dims.push_str(&format!(" Ø{}", fmt(d))),
            _ => {}
        }
        if let Some(m) = self.num("minorDiameter", f) {
            dims.push_str(&format!(" (minor Ø{})", fmt(m)));
        }
        if let Some(w) = self.num("width", f) {
            dims.push_str(&format!(" {} wide", fmt(w)));
        }
        if let (Some(es), Some(ei)) = (self.num("upperDeviation", f), self.num("lowerDeviation", f))
            && (es != 0.0 || ei != 0.0)
        {
            dims.push_str(&format!(" {:+}/{:+}", es, ei));
        }
        format!("{what} `{}`{dims}", local_name(f))
    }
}

/// A number as people write it: `12`, `4.5`, `0.008`.
fn fmt(v: f64) -> String {
    let s = format!("{v}");
    s.strip_suffix(".0").map(str::to_string).unwrap_or(s)
}

/// (attachment id, passive part id).
type SlotKey = (String, String);

/// (moving feature, passive feature, a third IRI: the kind or the reason).
type PairRow = (String, String, String);

/// Candidates (accepted or not), misses and hints by slot, for the diagnostics.
#[derive(Default)]
struct DiagFacts {
    /// slot -> (moving feature, passive feature, kind) IRIs
    candidates: FxHashMap<SlotKey, Vec<PairRow>>,
    /// slot -> (moving feature, passive feature, reason) IRIs
    misses: FxHashMap<SlotKey, Vec<PairRow>>,
    /// "attachment id \0 moving feature IRI" -> (part id, feature IRI) that would fit
    hints: FxHashMap<String, Vec<(String, String)>>,
}

impl DiagFacts {
    fn read(facts: &Facts<'_>) -> DiagFacts {
        let model = facts.model;
        let mut d = DiagFacts::default();
        let slot_of = |a: &Term, p: &Term| -> Option<SlotKey> {
            Some((
                facts.id(term_iri(a)?).to_string(),
                facts.id(term_iri(p)?).to_string(),
            ))
        };
        for row in model.facts(&Pred::name("mate_candidate")) {
            if let [a, _m, mf, p, pf, k, _, _] = &row[..]
                && let (Some(slot), Some(mf), Some(pf), Some(k)) =
                    (slot_of(a, p), term_iri(mf), term_iri(pf), term_iri(k))
            {
                d.candidates.entry(slot).or_default().push((
                    mf.to_string(),
                    pf.to_string(),
                    k.to_string(),
                ));
            }
        }
        for row in model.facts(&Pred::name("mate_miss")) {
            if let [a, mf, p, pf, why] = &row[..]
                && let (Some(slot), Some(mf), Some(pf), Some(why)) =
                    (slot_of(a, p), term_iri(mf), term_iri(pf), term_iri(why))
            {
                d.misses.entry(slot).or_default().push((
                    mf.to_string(),
                    pf.to_string(),
                    why.to_string(),
                ));
            }
        }
        for row in model.facts(&Pred::name("mate_hint")) {
            if let [a, mf, q, qf] = &row[..]
                && let (Some(a), Some(mf), Some(q), Some(qf)) =
                    (term_iri(a), term_iri(mf), term_iri(q), term_iri(qf))
            {
                d.hints
                    .entry(format!("{}\u{0}{}", facts.id(a), mf))
                    .or_default()
                    .push((facts.id(q).to_string(), qf.to_string()));
            }
        }
        for v in d.candidates.values_mut() {
            v.sort();
            v.dedup();
        }
        for v in d.misses.values_mut() {
            v.sort();
            v.dedup();
        }
        for v in d.hints.values_mut() {
            v.sort();
            v.dedup();
        }
        d
    }
}

fn term_iri(t: &Term) -> Option<&str> {
    match t {
        Term::Iri(i) => Some(i),
        _ => None,
    }
}

/// Assigns the mission's mates and checks the attachments against them. Without a
/// mission, nothing.
pub fn assign(kb: &KnowledgeBase, model: &Model) -> (Mates, Vec<Diagnostic>) {
    let Some(info) = kb.mission() else {
        return (Mates::default(), Vec::new());
    };
    let facts = Facts {
        model,
        ns: &info.namespace,
    };
    let mut diags = Vec::new();
    // options per slot, from the rules
    let mut options: FxHashMap<(String, String), Vec<Opt>> = FxHashMap::default();
    for row in model.facts(&Pred::name("mate_option")) {
        let [a, _m, mf, p, pf, k, fit, rank] = &row[..] else {
            continue;
        };
        let (Some(a), Some(mf), Some(p), Some(pf), Some(k), Some(fit)) = (
            term_iri(a),
            term_iri(mf),
            term_iri(p),
            term_iri(pf),
            term_iri(k),
            term_iri(fit),
        ) else {
            continue;
        };
        options
            .entry((facts.id(a).to_string(), facts.id(p).to_string()))
            .or_default()
            .push(Opt {
                mf: mf.to_string(),
                pf: pf.to_string(),
                kind: k.to_string(),
                fit: fit.to_string(),
                rank: rank.as_num().map_or(f64::MAX, |n| n.as_f64()),
            });
    }
    for v in options.values_mut() {
        v.sort_by(|x, y| {
            x.rank
                .total_cmp(&y.rank)
                .then_with(|| x.pf.cmp(&y.pf))
                .then_with(|| x.mf.cmp(&y.mf))
                .then_with(|| x.kind.cmp(&y.kind))
        });
        v.dedup_by(|x, y| x.mf == y.mf && x.pf == y.pf && x.kind == y.kind);
    }
    // every candidate, misses and hints: read only when a diagnostic needs them
    let mut dfacts: Option<DiagFacts> = None;
    let att_type = facts.asm("attachmentType");
    let has_feature = facts.asm("hasFeature");
    let comment = Pred::iri(&format!("{}comment", vocab::RDFS));
    let label = Pred::iri(&format!("{}label", vocab::RDFS));
    let type_label = |t: &str| {
        facts
            .text(&label, t)
            .unwrap_or_else(|| words(local_name(t)))
    };
    let part_type: FxHashMap<&str, &str> = info
        .parts
        .iter()
        .map(|(id, t)| (id.as_str(), t.as_str()))
        .collect();
    let part_desc = |p: &str| match part_type.get(p) {
        Some(t) => format!("`{p}` ({})", local_name(t)),
        None => format!("`{p}`"),
    };

    // capacities of the features used by options, numbered as resources
    let mut res_index: FxHashMap<(String, String), Resource> = FxHashMap::default();
    let mut res_cap: Vec<usize> = Vec::new();
    let mut res_name: Vec<(String, String)> = Vec::new();
    let mut cap_of_feature: FxHashMap<String, Option<usize>> = FxHashMap::default();
    let mut capacity = |f: &str| -> Option<usize> {
        if let Some(c) = cap_of_feature.get(f) {
            return *c;
        }
        let own = facts.num("mateCapacity", f);
        let c = own.or_else(|| {
            facts
                .iris(&Pred::iri(vocab::RDF_TYPE), f)
                .iter()
                .filter_map(|c| facts.num("defaultMateCapacity", c))
                .reduce(f64::min)
        });
        let c = c.map(|c| {
            if c.is_finite() && c > 0.0 {
                c as usize
            } else {
                0
            }
        });
        cap_of_feature.insert(f.to_string(), c);
        c
    };

    struct Slot {
        att: usize,
        passive: String,
        opts: Vec<Opt>,
        /// the resource of each option (the finite side: the passive feature, else the
        /// moving one), and a second one when both sides are finite
        res: Vec<(Option<Resource>, Option<Resource>)>,
        declared: bool,
        chosen: Option<usize>,
    }
    let mut slots: Vec<Slot> = Vec::new();
    let mut types: Vec<Option<String>> = Vec::with_capacity(info.attachments.len());
    let mut requires: Vec<bool> = Vec::with_capacity(info.attachments.len());
    for (i, a) in info.attachments.iter().enumerate() {
        let parts = &info.attachment_parts[i];
        let a_iri = facts.iri(a);
        let t = facts.iris(&att_type, &a_iri).into_iter().min();
        let req = t
            .as_deref()
            .is_some_and(|t| facts.holds("requiresMate", t, &Term::Bool(true)));
        let loc = info.attachment_locs[i].clone();
        let moving = &parts[0];
        if t.is_none() {
            // the pairs that were tried, if any, say why nothing applies
            let df = dfacts.get_or_insert_with(|| DiagFacts::read(&facts));
            let tried = parts[1..].iter().find_map(|p| {
                let key = (a.clone(), p.clone());
                df.misses
                    .get(&key)
                    .filter(|v| !v.is_empty())
                    .map(|v| (p, v))
            });
            if let Some((p, misses)) = tried {
                diags.push(no_mate(
                    &facts,
                    a,
                    moving,
                    p,
                    None,
                    &[],
                    misses,
                    &df.hints,
                    &part_desc,
                    &type_label,
                    loc.clone(),
                ));
                types.push(None);
                requires.push(false);
                continue;
            }
            diags.push(
                Diagnostic::error(
                    "no-attachment-type",
                    format!(
                        "attachment `{a}` has no type: no mate of {} and its other parts implies one, and its part type has no asm:defaultAttachmentType",
                        part_desc(&parts[0])
                    ),
                )
                .at(loc.clone())
                .hint("declare `type:` (e.g. `type: placing`), or give the part types features that mate (docs/VOCABULARY.md, \"Mates\")"),
            );
        }
        types.push(t);
        requires.push(req);
        let declared = &info.declared_mates[i];
        for p in &parts[1..] {
            let key = (a.clone(), p.clone());
            let mut opts = options.remove(&key).unwrap_or_default();
            let decl: Vec<&crate::mission::MateDecl> =
                declared.iter().filter(|d| &d.passive.part == p).collect();
            let is_declared = !decl.is_empty();
            if let Some(d) = decl.first() {
                // the declared features, resolved on the parts' features
                let mf = resolve(
                    &facts,
                    &has_feature,
                    moving,
                    &d.moving,
                    &part_type,
                    &mut diags,
                );
                let pf = resolve(&facts, &has_feature, p, &d.passive, &part_type, &mut diags);
                let (Some(mf), Some(pf)) = (mf, pf) else {
                    continue;
                };
                opts.retain(|o| o.mf == mf && o.pf == pf);
                if opts.is_empty() {
                    let df = dfacts.get_or_insert_with(|| DiagFacts::read(&facts));
                    let why = df
                        .misses
                        .get(&key)
                        .and_then(|v| v.iter().find(|(x, y, _)| x == &mf && y == &pf))
                        .map(|(_, _, why)| {
                            facts
                                .text(&comment, why)
                                .unwrap_or_else(|| words(local_name(why)))
                        })
                        .or_else(|| {
                            df.candidates
                                .get(&key)
                                .and_then(|v| v.iter().find(|(x, y, _)| x == &mf && y == &pf))
                                .map(|(_, _, k)| {
                                    format!(
                                        "they make a {} mate, which {} does not accept",
                                        words(local_name(k)),
                                        types[i].as_deref().map_or(
                                            "an untyped attachment".into(),
                                            |t| format!("`{}`", type_label(t))
                                        )
                                    )
                                })
                        })
                        .unwrap_or_else(|| "their roles do not mate".into());
                    diags.push(
                        Diagnostic::error(
                            "mate-rejected",
                            format!(
                                "declared mate of `{a}`: {} of `{moving}` does not mate {} of `{p}`: {why}",
                                facts.describe(&mf),
                                facts.describe(&pf)
                            ),
                        )
                        .at(d.moving.loc.clone())
                        .hint("name features that fit, or leave `mates:` out and let the rules choose (`asmkb mates` lists the candidates)"),
                    );
                    continue;
                }
            }
            if opts.is_empty() {
                if req {
                    let df = dfacts.get_or_insert_with(|| DiagFacts::read(&facts));
                    diags.push(no_mate(
                        &facts,
                        a,
                        moving,
                        p,
                        types[i].as_deref(),
                        df.candidates.get(&key).map_or(&[][..], Vec::as_slice),
                        df.misses.get(&key).map_or(&[][..], Vec::as_slice),
                        &df.hints,
                        &part_desc,
                        &type_label,
                        loc.clone(),
                    ));
                }
                continue;
            }
            let res = opts
                .iter()
                .map(|o| {
                    let mut side = |part: &str, f: &str| -> Option<Resource> {
                        let cap = capacity(f)?;
                        let key = (part.to_string(), f.to_string());
                        Some(*res_index.entry(key.clone()).or_insert_with(|| {
                            res_cap.push(cap);
                            res_name.push(key);
                            res_cap.len() - 1
                        }))
                    };
                    let pr = side(p, &o.pf);
                    let mr = side(moving, &o.mf);
                    match (pr, mr) {
                        (Some(x), y) => (Some(x), y),
                        (None, y) => (y, None),
                    }
                })
                .collect();
            slots.push(Slot {
                att: i,
                passive: p.clone(),
                opts,
                res,
                declared: is_declared,
                chosen: None,
            });
        }
    }

    // the matching: each slot its best free option, else an augmenting path
    let mut used: Vec<Vec<usize>> = vec![Vec::new(); res_cap.len()];
    let mut second_used: Vec<usize> = vec![0; res_cap.len()];
    let mut whys: Vec<String> = vec![String::new(); slots.len()];
    fn free(
        used: &[Vec<usize>],
        second: &[usize],
        cap: &[usize],
        r: (Option<Resource>, Option<Resource>),
    ) -> bool {
        r.0.is_none_or(|x| used[x].len() + second[x] < cap[x])
            && r.1.is_none_or(|y| used[y].len() + second[y] < cap[y])
    }
    /// Finds a new option for slot `s` (not through resources seen), moving others.
    fn augment(
        s: usize,
        slots: &mut [Slot],
        used: &mut [Vec<usize>],
        second: &mut [usize],
        cap: &[usize],
        seen: &mut [bool],
        depth: usize,
    ) -> bool {
        if depth > 2_000 {
            return false;
        }
        for o in 0..slots[s].opts.len() {
            let (r, r2) = slots[s].res[o];
            if r2.is_some_and(|y| used[y].len() + second[y] >= cap[y]) {
                continue;
            }
            let Some(r) = r else {
                take(s, o, slots, used, second);
                return true;
            };
            if seen[r] {
                continue;
            }
            seen[r] = true;
            if used[r].len() + second[r] < cap[r] {
                take(s, o, slots, used, second);
                return true;
            }
            let holders = used[r].clone();
            for h in holders {
                if slots[h].declared {
                    continue;
                }
                let old = slots[h].chosen;
                release(h, slots, used, second);
                if augment(h, slots, used, second, cap, seen, depth + 1) {
                    take(s, o, slots, used, second);
                    return true;
                }
                if let Some(old) = old {
                    take(h, old, slots, used, second);
                }
            }
        }
        false
    }
    fn take(s: usize, o: usize, slots: &mut [Slot], used: &mut [Vec<usize>], second: &mut [usize]) {
        let (r, r2) = slots[s].res[o];
        if let Some(r) = r {
            used[r].push(s);
        }
        if let Some(y) = r2 {
            second[y] += 1;
        }
        slots[s].chosen = Some(o);
    }
    fn release(s: usize, slots: &mut [Slot], used: &mut [Vec<usize>], second: &mut [usize]) {
        if let Some(o) = slots[s].chosen.take() {
            let (r, r2) = slots[s].res[o];
            if let Some(r) = r {
                used[r].retain(|&x| x != s);
            }
            if let Some(y) = r2 {
                second[y] -= 1;
            }
        }
    }
    // declared slots first (their single option), then the rest in file order
    let order: Vec<usize> = (0..slots.len())
        .filter(|&s| slots[s].declared)
        .chain((0..slots.len()).filter(|&s| !slots[s].declared))
        .collect();
    for s in order {
        let first_free = (0..slots[s].opts.len())
            .find(|&o| free(&used, &second_used, &res_cap, slots[s].res[o]));
        if let Some(o) = first_free {
            take(s, o, &mut slots, &mut used, &mut second_used);
            continue;
        }
        let mut seen = vec![false; res_cap.len()];
        if !augment(
            s,
            &mut slots,
            &mut used,
            &mut second_used,
            &res_cap,
            &mut seen,
            0,
        ) {
            let sl = &slots[s];
            let a = &info.attachments[sl.att];
            let moving = &info.attachment_parts[sl.att][0];
            let taken: Vec<String> = sl
                .opts
                .iter()
                .zip(&sl.res)
                .filter_map(|(_, (r, _))| {
                    let r = (*r)?;
                    let holders: Vec<String> = used[r]
                        .iter()
                        .map(|&h| format!("`{}`", info.attachments[slots[h].att]))
                        .collect();
                    let (part, f) = &res_name[r];
                    Some(format!(
                        "{} of `{part}` takes {} and has {}",
                        facts.describe(f),
                        plural(res_cap[r], "mate"),
                        if holders.is_empty() {
                            "them".to_string()
                        } else {
                            holders.join(", ")
                        }
                    ))
                })
                .collect();
            diags.push(
                Diagnostic::error(
                    "mate-taken",
                    format!(
                        "attachment `{a}`: every feature of {} that {} could mate is taken: {}",
                        part_desc(&sl.passive),
                        part_desc(moving),
                        taken.join("; ")
                    ),
                )
                .at(info.attachment_locs[sl.att].clone())
                .hint(format!(
                    "give `{}` more features of that kind, declare a larger asm:mateCapacity on the feature, or join `{moving}` to another part",
                    sl.passive
                )),
            );
        }
    }
    // why each slot has its mate
    for (s, sl) in slots.iter().enumerate() {
        let Some(o) = sl.chosen else { continue };
        whys[s] = if sl.declared {
            "declared in the mission".into()
        } else if sl.opts.len() == 1 {
            "the only candidate".into()
        } else if o == 0 {
            format!(
                "the best of {} candidates (rank {})",
                sl.opts.len(),
                fmt(round3(sl.opts[0].rank))
            )
        } else {
            let taken: Vec<String> = sl.opts[..o]
                .iter()
                .zip(&sl.res)
                .filter_map(|(b, (r, _))| {
                    let holders: Vec<String> = used[(*r)?]
                        .iter()
                        .map(|&h| format!("`{}`", info.attachments[slots[h].att]))
                        .collect();
                    Some(format!(
                        "`{}` is taken by {}",
                        local_name(&b.pf),
                        holders.join(", ")
                    ))
                })
                .collect();
            let more = taken.len().saturating_sub(2);
            let mut shown = taken[..taken.len().min(2)].join(", ");
            if more > 0 {
                shown.push_str(&format!(" and {more} more"));
            }
            format!("candidate {} of {}: {shown}", o + 1, sl.opts.len())
        };
    }
    let mut by_attachment: BTreeMap<String, Vec<Mate>> = BTreeMap::new();
    for (s, sl) in slots.iter().enumerate() {
        let Some(o) = sl.chosen else { continue };
        let opt = &sl.opts[o];
        let a = &info.attachments[sl.att];
        by_attachment.entry(a.clone()).or_default().push(Mate {
            moving_part: info.attachment_parts[sl.att][0].clone(),
            moving_feature: local_name(&opt.mf).to_string(),
            passive_part: sl.passive.clone(),
            passive_feature: local_name(&opt.pf).to_string(),
            kind: local_name(&opt.kind).to_string(),
            fit: local_name(&opt.fit).to_string(),
            kind_iri: opt.kind.clone(),
            fit_iri: opt.fit.clone(),
            why: std::mem::take(&mut whys[s]),
        });
    }
    // the attachment-level checks
    let implies = facts.asm("impliesType");
    let applicable = facts.asm("applicableSkill");
    let handles = facts.asm("handlesFit");
    for (i, a) in info.attachments.iter().enumerate() {
        let Some(t) = types[i].as_deref() else {
            continue;
        };
        let mates = by_attachment.get(a).map_or(&[][..], Vec::as_slice);
        let n_passive = info.attachment_parts[i].len() - 1;
        if !requires[i] || mates.len() < n_passive {
            // a missing mate is already reported
            continue;
        }
        let fastens = mates
            .iter()
            .any(|m| facts.iris(&implies, &m.kind_iri).iter().any(|x| x == t));
        if !fastens {
            let list: Vec<String> = mates.iter().map(|m| m.to_string()).collect();
            diags.push(
                Diagnostic::error(
                    "no-fastening-mate",
                    format!(
                        "attachment `{a}` is {} but none of its mates fastens: {}",
                        type_label(t),
                        list.join("; ")
                    ),
                )
                .at(info.attachment_locs[i].clone())
                .hint(format!(
                    "{} needs a mate of a kind that implies it (ontology/mates.ttl, asm:impliesType): e.g. a threaded hole for a screw's thread",
                    type_label(t)
                )),
            );
        }
        let prims = facts.iris(&applicable, &facts.iri(a));
        for m in mates {
            let fit = &m.fit_iri;
            let made = prims.iter().any(|p| {
                let h = facts.iris(&handles, p);
                h.is_empty() || h.contains(fit)
            });
            if !made {
                let names: Vec<String> = prims
                    .iter()
                    .map(|p| format!("`{}`", local_name(p)))
                    .collect();
                diags.push(
                    Diagnostic::error(
                        "fit-needs-skill",
                        format!(
                            "attachment `{a}`: mate {m} is a {} and no applicable primitive makes one (applicable: {})",
                            words(&m.fit),
                            if names.is_empty() { "none".into() } else { names.join(", ") }
                        ),
                    )
                    .at(info.attachment_locs[i].clone())
                    .hint(format!(
                        "add a skill primitive with `asm:handlesFit <{}>` that achieves {} (a force-controlled press insertion for an interference fit), or change the parts' tolerances",
                        m.fit_iri,
                        type_label(t)
                    )),
                );
            }
        }
    }
    crate::diag::sort(&mut diags);
    (Mates { by_attachment }, diags)
}

fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

fn plural(n: usize, what: &str) -> String {
    if n == 1 {
        format!("1 {what}")
    } else {
        format!("{n} {what}s")
    }
}

/// The feature of `part` a declared mate names: its local name, or that name after the
/// part type's name and a dash; an error (with the part's features) otherwise.
fn resolve(
    facts: &Facts<'_>,
    has_feature: &Pred,
    part: &str,
    r: &FeatureRef,
    part_type: &FxHashMap<&str, &str>,
    diags: &mut Vec<Diagnostic>,
) -> Option<String> {
    let mut features = facts.iris(has_feature, &facts.iri(part));
    features.sort();
    features.dedup();
    let type_local = part_type.get(part).map(|t| local_name(t)).unwrap_or("");
    let name = r.feature.as_str();
    let exact = features.iter().find(|f| local_name(f) == name);
    let prefixed = features
        .iter()
        .find(|f| local_name(f) == format!("{type_local}-{name}"));
    let suffixed: Vec<&String> = features
        .iter()
        .filter(|f| local_name(f).ends_with(&format!("-{name}")))
        .collect();
    if let Some(f) = exact.or(prefixed) {
        return Some(f.clone());
    }
    if let [f] = suffixed[..] {
        return Some(f.clone());
    }
    let names: Vec<&str> = features.iter().map(|f| local_name(f)).collect();
    diags.push(
        Diagnostic::error(
            "unknown-feature",
            format!(
                "part `{part}` ({type_local}) has no feature `{name}`{}",
                if suffixed.len() > 1 {
                    " (several end with it)"
                } else {
                    ""
                }
            ),
        )
        .at(r.loc.clone())
        .hint(if names.is_empty() {
            format!("`{type_local}` has no features; give it some with asm:hasFeature")
        } else {
            format!("its features: {}", names.join(", "))
        }),
    );
    None
}

/// The diagnostic of a slot without an option: the declared type contradicted by the
/// features, or no feature that mates, with what was tried and why it failed.
#[allow(clippy::too_many_arguments)]
fn no_mate(
    facts: &Facts<'_>,
    a: &str,
    moving: &str,
    p: &str,
    t: Option<&str>,
    candidates: &[(String, String, String)],
    misses: &[(String, String, String)],
    hints: &FxHashMap<String, Vec<(String, String)>>,
    part_desc: &dyn Fn(&str) -> String,
    type_label: &dyn Fn(&str) -> String,
    loc: Location,
) -> Diagnostic {
    let implies = facts.asm("impliesType");
    let comment = Pred::iri(&format!("{}comment", vocab::RDFS));
    // candidates of another kind: the features say another type
    let other: Vec<(String, &(String, String, String))> = candidates
        .iter()
        .flat_map(|c| facts.iris(&implies, &c.2).into_iter().map(move |u| (u, c)))
        .filter(|(u, _)| Some(u.as_str()) != t)
        .collect();
    if let (Some(t), Some((u, c))) = (t, other.first()) {
        let name = facts
            .text(&Pred::iri(&vocab::asm("typeName")), u)
            .unwrap_or_else(|| local_name(u).to_string());
        return Diagnostic::error(
            "type-contradicted",
            format!(
                "attachment `{a}` is {}, but the features of {} and {} make {}: {} of `{moving}` and {} of `{p}` ({})",
                type_label(t),
                part_desc(moving),
                part_desc(p),
                type_label(u),
                facts.describe(&c.0),
                facts.describe(&c.1),
                words(local_name(&c.2))
            ),
        )
        .at(loc)
        .hint(format!("declare `type: {name}`, or leave `type:` out to use the type the features imply"));
    }
    let mut tried: Vec<String> = misses
        .iter()
        .take(3)
        .map(|(mf, pf, why)| {
            format!(
                "{} of `{moving}` does not fit {} of `{p}`: {}",
                facts.describe(mf),
                facts.describe(pf),
                facts
                    .text(&comment, why)
                    .unwrap_or_else(|| words(local_name(why)))
            )
        })
        .collect();
    if misses.len() > 3 {
        tried.push(format!("and {} more pairs", misses.len() - 3));
    }
    let purpose = match t {
        Some(t) => format!(" for {}", type_label(t)),
        None => " (and it has no type)".into(),
    };
    let message = if tried.is_empty() {
        format!(
            "attachment `{a}`: no feature of {} mates a feature of {}{purpose}: none of their features has a role that {} accepts",
            part_desc(moving),
            part_desc(p),
            t.map_or("any mate kind".into(), type_label)
        )
    } else {
        format!(
            "attachment `{a}`: no feature of {} mates a feature of {}{purpose}: {}",
            part_desc(moving),
            part_desc(p),
            tried.join("; ")
        )
    };
    let mut would: Vec<String> = Vec::new();
    for (mf, _, _) in misses {
        if let Some(v) = hints.get(&format!("{a}\u{0}{mf}")) {
            for (q, qf) in v {
                let s = format!("{} of `{q}`", facts.describe(qf));
                if !would.contains(&s) {
                    would.push(s);
                }
            }
        }
    }
    let hint = if would.is_empty() {
        format!(
            "no part of the mission has a feature that fits; give `{p}`'s part type one, or declare the type the parts make"
        )
    } else {
        would.truncate(5);
        format!(
            "features of the mission that would fit: {}",
            would.join(", ")
        )
    };
    Diagnostic::error("no-mate", message).at(loc).hint(hint)
}
