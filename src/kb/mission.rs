//! A typed [`Mission`] becomes triples (see docs/VOCABULARY.md, "Attachments"), each
//! remembered with the line and column it was written at. A part's placement becomes
//! `m:pA asm:placement <.../mission/NAME/placement#pA>`, a pose node (`asm:x` .. `asm:qw`,
//! each component at the place it was written) that [`super::geometry`] reads.

use oxigraph::model::{Literal, NamedNode, Term};

use super::PartType;
use crate::diag::{Diagnostic, Location};
use crate::mission::{Mission, suggest};
use crate::vocab;

/// What the KB knows about the loaded mission.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MissionInfo {
    pub name: String,
    pub file: String,
    /// The named graph of the mission's triples.
    pub graph: String,
    /// The namespace of its parts and attachments (`m:`).
    pub namespace: String,
    /// (part id, part type IRI)
    pub parts: Vec<(String, String)>,
    /// attachment ids in file order
    pub attachments: Vec<String>,
    /// each attachment's parts as written (the first is the moving part)
    pub attachment_parts: Vec<Vec<String>>,
    /// where each attachment was declared
    pub attachment_locs: Vec<Location>,
    /// the mates each attachment's `mates:` names (in attachment order)
    pub declared_mates: Vec<Vec<crate::mission::MateDecl>>,
    pub blocked_by: usize,
    pub stability_groups: usize,
    pub triples: usize,
}

fn normalize(s: &str) -> String {
    s.chars()
        .filter(|c| c.is_alphanumeric())
        .flat_map(|c| c.to_lowercase())
        .collect()
}

/// Mission triples, each with the place it was written.
pub(super) type LocatedTriples = super::provenance::MissionTriples;

pub(super) fn to_triples(
    m: &Mission,
    part_types: &[PartType],
    att_types: &[(String, Vec<String>)],
    why: &dyn Fn(&str) -> Option<(String, String)>,
) -> Result<(MissionInfo, LocatedTriples), Vec<Diagnostic>> {
    let ns = vocab::mission_ns(&m.name);
    let graph = vocab::mission_graph(&m.name);
    let node = |id: &str| NamedNode::new_unchecked(format!("{ns}{id}"));
    let asm = |l: &str| NamedNode::new_unchecked(vocab::asm(l));
    let rdf_type = NamedNode::new_unchecked(vocab::RDF_TYPE);
    let mission_node = NamedNode::new_unchecked(ns.clone());
    let mut out = LocatedTriples::default();
    let mut errors = Vec::new();
    let top = Location::new(&m.file, 1, 1);
    let mut push = |s: &NamedNode, p: &NamedNode, o: Term, loc: &Location| {
        out.push(s.as_ref().into(), p.as_ref(), o, loc);
    };

    push(&mission_node, &rdf_type, asm("Mission").into(), &top);
    push(
        &mission_node,
        &asm("missionName"),
        Literal::new_simple_literal(&m.name).into(),
        &top,
    );

    let names: Vec<String> = part_types.iter().map(|p| p.name.clone()).collect();
    let mut parts = Vec::new();
    for p in &m.parts {
        let matches: Vec<&PartType> = part_types
            .iter()
            .filter(|t| {
                t.name == p.part_type.value || t.label.as_deref() == Some(&p.part_type.value)
            })
            .collect();
        let ty = match matches.as_slice() {
            [] => {
                let message = format!(
                    "part `{}` has unknown part type `{}`",
                    p.id.value, p.part_type.value
                );
                errors.push(match why(&p.part_type.value) {
                    Some((why, fix)) => {
                        Diagnostic::error("unknown-part-type", format!("{message}: {why}"))
                            .at(p.part_type.loc.clone())
                            .hint(fix)
                    }
                    None => Diagnostic::error("unknown-part-type", message)
                        .at(p.part_type.loc.clone())
                        .hint(format!(
                            "{}; a new part type is a Turtle class below asm:Part, loaded with --kb FILE",
                            suggest(&p.part_type.value, &names, "known part types")
                        )),
                });
                continue;
            }
            [one] => *one,
            many => {
                let mut iris: Vec<&str> = many.iter().map(|t| t.iri.as_str()).collect();
                iris.sort();
                errors.push(
                    Diagnostic::error(
                        "ambiguous-part-type",
                        format!(
                            "part type `{}` of part `{}` is declared more than once: {}",
                            p.part_type.value,
                            p.id.value,
                            iris.join(", ")
                        ),
                    )
                    .at(p.part_type.loc.clone())
                    .hint("rename one of the classes (local names must be unique)"),
                );
                continue;
            }
        };
        let s = node(&p.id.value);
        let t = NamedNode::new_unchecked(ty.iri.clone());
        push(&s, &rdf_type, t.into(), &p.part_type.loc);
        push(&s, &rdf_type, asm("Part").into(), &p.id.loc);
        push(
            &s,
            &asm("partId"),
            Literal::new_simple_literal(&p.id.value).into(),
            &p.id.loc,
        );
        push(
            &s,
            &asm("inMission"),
            mission_node.clone().into(),
            &p.id.loc,
        );
        push(&mission_node, &asm("hasPart"), s.clone().into(), &p.id.loc);
        if let Some(pl) = &p.placement {
            let pose = NamedNode::new_unchecked(format!(
                "{}/placement#{}",
                ns.trim_end_matches('#'),
                p.id.value
            ));
            push(&s, &asm("placement"), pose.clone().into(), &pl.loc);
            push(&pose, &rdf_type, asm("Pose").into(), &pl.loc);
            for (key, c) in &pl.components {
                let lit = Literal::new_typed_literal(
                    c.value.to_string(),
                    NamedNode::new_unchecked(format!("{}decimal", vocab::XSD)),
                );
                push(&pose, &asm(key), lit.into(), &c.loc);
            }
        }
        parts.push((p.id.value.clone(), ty.iri.clone()));
    }

    let type_names: Vec<String> = att_types
        .iter()
        .flat_map(|(_, names)| names.first().cloned())
        .map(|n| kebab(&n))
        .collect();
    for a in &m.attachments {
        let s = node(&a.id.value);
        push(&s, &rdf_type, asm("Attachment").into(), &a.id.loc);
        push(
            &s,
            &asm("attachmentId"),
            Literal::new_simple_literal(&a.id.value).into(),
            &a.id.loc,
        );
        push(
            &s,
            &asm("inMission"),
            mission_node.clone().into(),
            &a.id.loc,
        );
        push(
            &mission_node,
            &asm("hasAttachment"),
            s.clone().into(),
            &a.id.loc,
        );
        for (i, p) in a.parts.iter().enumerate() {
            push(&s, &asm("involves"), node(&p.value).into(), &p.loc);
            if i == 0 {
                push(&s, &asm("movingPart"), node(&p.value).into(), &p.loc);
            } else if i + 1 == a.parts.len() {
                push(&s, &asm("lastPart"), node(&p.value).into(), &p.loc);
            }
        }
        if let Some(k) = &a.kind {
            let want = normalize(&k.value);
            let found = att_types
                .iter()
                .find(|(_, names)| names.iter().any(|n| normalize(n) == want));
            match found {
                Some((iri, _)) => push(
                    &s,
                    &asm("declaredType"),
                    NamedNode::new_unchecked(iri.clone()).into(),
                    &k.loc,
                ),
                None => errors.push(
                    Diagnostic::error(
                        "unknown-attachment-type",
                        format!("attachment `{}` has unknown type `{}`", a.id.value, k.value),
                    )
                    .at(k.loc.clone())
                    .hint(suggest(&k.value, &type_names, "attachment types")),
                ),
            }
        }
        for (i, mate) in a.mates.iter().enumerate() {
            let mn = node(&format!("{}-mate-{i}", a.id.value));
            let loc = &mate.moving.loc;
            push(&mn, &rdf_type, asm("Mate").into(), loc);
            push(&mn, &asm("mateOf"), s.clone().into(), loc);
            push(&s, &asm("declaredMate"), mn.clone().into(), loc);
            for (part_p, name_p, r) in [
                ("movingPartOfMate", "movingFeatureName", &mate.moving),
                ("passivePartOfMate", "passiveFeatureName", &mate.passive),
            ] {
                push(&mn, &asm(part_p), node(&r.part).into(), &r.loc);
                push(
                    &mn,
                    &asm(name_p),
                    Literal::new_simple_literal(&r.feature).into(),
                    &r.loc,
                );
            }
        }
        if let Some(d) = &a.approach {
            push(
                &s,
                &asm("approach"),
                asm(d.value.local_name()).into(),
                &d.loc,
            );
        }
    }
    for b in &m.blocked_by {
        push(
            &node(&b.attachment.value),
            &asm("blockedBy"),
            node(&b.part.value).into(),
            &b.part.loc,
        );
    }
    for (i, g) in m.stability_groups.iter().enumerate() {
        let s = node(&format!("stability-group-{i}"));
        push(&s, &rdf_type, asm("StabilityGroup").into(), &g.loc);
        push(&s, &asm("inMission"), mission_node.clone().into(), &g.loc);
        push(
            &mission_node,
            &asm("hasStabilityGroup"),
            s.clone().into(),
            &g.loc,
        );
        for mem in &g.members {
            push(&s, &asm("groupMember"), node(&mem.value).into(), &mem.loc);
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let info = MissionInfo {
        name: m.name.clone(),
        file: m.file.clone(),
        graph,
        namespace: ns,
        parts,
        attachments: m.attachments.iter().map(|a| a.id.value.clone()).collect(),
        attachment_parts: m
            .attachments
            .iter()
            .map(|a| a.parts.iter().map(|p| p.value.clone()).collect())
            .collect(),
        attachment_locs: m.attachments.iter().map(|a| a.id.loc.clone()).collect(),
        declared_mates: m.attachments.iter().map(|a| a.mates.clone()).collect(),
        blocked_by: m.blocked_by.len(),
        stability_groups: m.stability_groups.len(),
        triples: out.len(),
    };
    Ok((info, out))
}

/// `cylindricalInsertion` -> `cylindrical-insertion`.
fn kebab(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars() {
        if c.is_uppercase() {
            out.push('-');
            out.extend(c.to_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}
