//! Builds the mission planner's typed input from the KB and the rules' model: the
//! attachments with their inferred types, reversibility and approaches, the
//! must-precede links (with where their blocked-by relation was written), same-motion
//! and stability groups. The planner itself never sees RDF.
//!
//! Must-precede links come from declared blocked-by relations (`asm:blockedBy`, located in
//! the mission file) and from those geometry derives (`asm:derivedBlockedBy`, whose origin
//! is the cast: moving part, approach, the parts hit, their shapes and placements). Where
//! both give a link, the declared relation's location is kept.

use std::collections::HashMap;

use oxigraph::model::{NamedNode, NamedNodeRef, TripleRef};
use petgraph::unionfind::UnionFind;

use super::{KnowledgeBase, local_name};
use crate::diag::{Diagnostic, Location};
use crate::mission::Direction;
use crate::mission_planner::{Attachment, Group, PlanProblem, Precedence};
use crate::rules::{Model, Pred, Term};
use crate::vocab;

fn asm(l: &str) -> Pred {
    Pred::iri(&vocab::asm(l))
}

fn iri_of(t: &Term) -> Option<&str> {
    match t {
        Term::Iri(i) => Some(i),
        _ => None,
    }
}

/// The objects of `pred` for each subject IRI.
fn objects(model: &Model, pred: &Pred) -> HashMap<String, Vec<String>> {
    let mut m: HashMap<String, Vec<String>> = HashMap::new();
    for row in model.facts(pred) {
        if let (Some(s), Some(o)) = (iri_of(&row[0]), iri_of(&row[1])) {
            m.entry(s.to_string()).or_default().push(o.to_string());
        }
    }
    for v in m.values_mut() {
        v.sort();
    }
    m
}

pub(crate) fn direction(iri: &str) -> Option<Direction> {
    let local = local_name(iri);
    [
        Direction::PosX,
        Direction::NegX,
        Direction::PosY,
        Direction::NegY,
        Direction::PosZ,
        Direction::NegZ,
    ]
    .into_iter()
    .find(|d| d.local_name() == local)
}

impl KnowledgeBase {
    /// The mission planner's input for the loaded mission.
    pub fn plan_problem(&self, model: &Model) -> Result<PlanProblem, Vec<Diagnostic>> {
        let Some(info) = self.mission() else {
            return Err(vec![
                Diagnostic::error("no-mission", "no mission is loaded").hint("pass a mission file"),
            ]);
        };
        let ns = info.namespace.as_str();
        let index: HashMap<String, usize> = info
            .attachments
            .iter()
            .enumerate()
            .map(|(i, a)| (format!("{ns}{a}"), i))
            .collect();
        let types = objects(model, &asm("attachmentType"));
        let reversed_by = objects(model, &asm("reversedBy"));
        let approach = objects(model, &asm("effectiveApproach"));
        let alternative = objects(model, &asm("alternativeApproach"));
        let reversible: std::collections::HashSet<String> = model
            .facts(&asm("reversible"))
            .into_iter()
            .filter(|r| r[1] == Term::Bool(true))
            .filter_map(|r| iri_of(&r[0]).map(str::to_string))
            .collect();
        let first =
            |m: &HashMap<String, Vec<String>>, k: &str| m.get(k).and_then(|v| v.first()).cloned();

        let mut attachments = Vec::new();
        for (i, id) in info.attachments.iter().enumerate() {
            let iri = format!("{ns}{id}");
            let kind = first(&types, &iri);
            let is_reversible = kind.as_ref().is_some_and(|k| reversible.contains(k));
            attachments.push(Attachment {
                id: id.clone(),
                parts: info.attachment_parts[i].clone(),
                kind: kind.as_deref().map(|k| local_name(k).to_string()),
                reversible: is_reversible,
                undo: kind
                    .as_ref()
                    .and_then(|k| first(&reversed_by, k))
                    .map(|u| local_name(&u).to_string()),
                approach: first(&approach, &iri).and_then(|d| direction(&d)),
                alternative_approach: first(&alternative, &iri).and_then(|d| direction(&d)),
                loc: info.attachment_locs[i].clone(),
            });
        }

        let blocked_by = NamedNode::new_unchecked(vocab::asm("blockedBy"));
        let derived_blocked_by = NamedNode::new_unchecked(vocab::asm("derivedBlockedBy"));
        let mut must_precede = Vec::new();
        let mut via = model.facts(&Pred::name("must_precede_via"));
        via.sort();
        for row in via {
            let (Some(a), Some(b), Some(p)) = (iri_of(&row[0]), iri_of(&row[1]), iri_of(&row[2]))
            else {
                continue;
            };
            let (Some(&before), Some(&after)) = (index.get(a), index.get(b)) else {
                continue;
            };
            let written = |pred: &NamedNode| {
                self.mission_provenance().get(TripleRef::new(
                    NamedNodeRef::new_unchecked(a),
                    pred.as_ref(),
                    NamedNodeRef::new_unchecked(p),
                ))
            };
            let loc = written(&blocked_by)
                .or_else(|| written(&derived_blocked_by))
                .unwrap_or_else(|| Location::file_only(&info.file));
            must_precede.push(Precedence {
                before,
                after,
                blocked: before,
                part: p.strip_prefix(ns).unwrap_or(p).to_string(),
                loc,
            });
        }

        let mut uf = UnionFind::<usize>::new(attachments.len());
        let mut in_motion = vec![false; attachments.len()];
        for row in model.facts(&Pred::name("same_motion")) {
            if let (Some(a), Some(b)) = (
                iri_of(&row[0]).and_then(|x| index.get(x)),
                iri_of(&row[1]).and_then(|x| index.get(x)),
            ) {
                uf.union(*a, *b);
                in_motion[*a] = true;
                in_motion[*b] = true;
            }
        }
        let mut groups: HashMap<usize, Vec<usize>> = HashMap::new();
        for (i, m) in in_motion.iter().enumerate() {
            if *m {
                groups.entry(uf.find(i)).or_default().push(i);
            }
        }
        let mut same_motion: Vec<Group> = groups
            .into_values()
            .map(|members| Group {
                loc: attachments[members[0]].loc.clone(),
                members,
            })
            .collect();
        same_motion.sort_by_key(|g| g.members[0]);

        let members = objects(model, &asm("groupMember"));
        let group_type = NamedNode::new_unchecked(vocab::asm("StabilityGroup"));
        let rdf_type = NamedNode::new_unchecked(vocab::RDF_TYPE);
        let mut stability_groups: Vec<Group> = members
            .iter()
            .filter(|(g, _)| g.starts_with(ns))
            .map(|(g, ms)| {
                let mut idx: Vec<usize> = ms.iter().filter_map(|m| index.get(m).copied()).collect();
                idx.sort();
                let loc = self
                    .mission_provenance()
                    .get(TripleRef::new(
                        NamedNodeRef::new_unchecked(g),
                        rdf_type.as_ref(),
                        group_type.as_ref(),
                    ))
                    .unwrap_or_else(|| Location::file_only(&info.file));
                Group { members: idx, loc }
            })
            .collect();
        stability_groups.sort_by_key(|g| g.members.first().copied());

        Ok(PlanProblem {
            mission: info.name.clone(),
            parts: info.parts.iter().map(|(p, _)| p.clone()).collect(),
            attachments,
            must_precede,
            stability_groups,
            same_motion,
        })
    }
}
