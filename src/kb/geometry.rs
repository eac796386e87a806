//! Geometry grounding in the KB layer: reads part-type shapes (`asm:shape`) and part
//! placements (`asm:placement`) from the store into [`crate::geometry`] values, and writes
//! what it derives back as triples in the graph [`GEOMETRY_GRAPH`], each remembered with
//! an origin naming the computation (`geometry: cast of m:pB along -z ...`), so that
//! proofs cite it:
//!
//! - features inferred from shapes (a cylinder of a part type that declares no feature
//!   becomes a cylindrical body with its diameter and length);
//! - `asm:derivedBlockedBy`: the moving part of each attachment cast along its effective
//!   approach into its placement; every other placed part it runs into blocks it.
//!
//! Use: [`ground`] before `materialize` (features), then [`merge_blocks`] with the model
//! (approaches come from the rules): it writes the blocks as facts, evaluates the rules again
//! (`rules/geometry.dl` makes must-precede links of them, as `rules/precedence.dl` does of
//! the declared ones) and compares derived with declared relations ([`compare_blocked_by`]).

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use nalgebra::{Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use oxigraph::model::{
    GraphName, GraphNameRef, Literal, NamedNode, NamedNodeRef, NamedOrBlankNode, Quad, Term,
    Triple, TripleRef,
};

use super::reason::ReasonError;
use super::{KbError, KnowledgeBase, Role, local_name};
use crate::diag::{Diagnostic, Location};
use crate::geometry::{
    self, ApproachQuery, DIRECTIONS, Pose, Primitive, Scene, ShapeError, ShapeSpec, Solid,
};
use crate::rules::{Limits, Model, Pred, Program, Term as RTerm};
use crate::vocab;

/// The named graph of the facts the geometry grounding derives.
pub const GEOMETRY_GRAPH: &str = "https://w3id.org/asmkb/graph/geometry";
/// The `asm:` predicates [`ground`] and [`ground_blocks`] write (besides `rdf:type`):
/// a query that names none of them, nor a rule's, can skip reasoning.
pub const GROUNDED_PREDICATES: &[&str] = &[
    "hasFeature",
    "diameter",
    "length",
    "axis",
    "derivedBlockedBy",
];
/// The namespace of the feature nodes it creates.
pub const GEOMETRY_NS: &str = "https://w3id.org/asmkb/geometry#";

const DIR_NAMES: [&str; 6] = ["posX", "negX", "posY", "negY", "posZ", "negZ"];
const DIR_LABELS: [&str; 6] = ["+x", "-x", "+y", "-y", "+z", "-z"];

/// A problem with a shape or a placement, before it is located in a file.
#[derive(Debug, Clone, PartialEq)]
struct Problem {
    message: String,
    /// The property to point at (`radius`); None: the `asm:shape` itself.
    property: Option<&'static str>,
}

/// (part IRI, file, problems) of a placement that cannot be read.
type BadPlacement = (String, String, Vec<Problem>);

/// A part type's shape as read from the store.
#[derive(Debug, Clone)]
pub struct ShapeRecord {
    pub part_type: String,
    /// The source (file as shown) that states the shape.
    pub file: String,
    pub spec: Result<ShapeSpec, Vec<String>>,
    problems: Vec<Problem>,
}

/// A blocked-by relation computed from geometry.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct DerivedBlock {
    /// Attachment id (mission-local name).
    pub attachment: String,
    /// Part id of the blocking part.
    pub part: String,
    /// What computed it: the moving part, the approach, the parts hit, with their shapes
    /// (and where those are written) and where their placements are written.
    pub computation: String,
    /// The attachment's moving part (the one cast).
    pub moving: String,
    /// The approach it was cast along (`+x` ... `-z`).
    pub direction: String,
}

/// One cast: an attachment's moving part along one direction.
#[derive(Debug, Clone, PartialEq)]
pub struct CastRecord {
    pub attachment: String,
    pub moving: String,
    /// `+x` ... `-z` (or the vector when not axis-aligned).
    pub direction: String,
    /// The effective approach (false: the rules' alternative approach).
    pub effective: bool,
    pub blockers: Vec<String>,
    pub mates: Vec<String>,
    pub computation: String,
}

/// A feature inferred from a shape.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeFeature {
    pub part_type: String,
    pub feature: String,
    pub class: String,
    pub diameter: f64,
    pub length: f64,
    pub computation: String,
}

/// What the grounding found.
#[derive(Debug, Clone, Default)]
pub struct Grounding {
    pub features: Vec<ShapeFeature>,
    pub casts: Vec<CastRecord>,
    pub blocks: Vec<DerivedBlock>,
    /// Mission parts that have no usable shape or no placement (not in the casts).
    pub ungrounded: Vec<String>,
}

fn asm(l: &str) -> NamedNode {
    NamedNode::new_unchecked(vocab::asm(l))
}

fn decimal(v: f64) -> Term {
    Literal::new_typed_literal(
        geometry::num(v),
        NamedNode::new_unchecked(format!("{}decimal", vocab::XSD)),
    )
    .into()
}

fn number(t: &Term) -> Option<f64> {
    match t {
        Term::Literal(l) => l
            .value()
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite()),
        _ => None,
    }
}

fn subject_of(t: &Term) -> Option<NamedOrBlankNode> {
    match t {
        Term::NamedNode(n) => Some(n.clone().into()),
        Term::BlankNode(b) => Some(b.clone().into()),
        _ => None,
    }
}

impl KnowledgeBase {
    /// The objects of `(s, p)` (none when the store cannot be read, as for a failed
    /// read of its quads).
    fn objects_of(&self, s: &NamedOrBlankNode, p: &NamedNode) -> Vec<Term> {
        let Ok(store) = self.store_for_subject(s, p.as_str()) else {
            return Vec::new();
        };
        store
            .quads_for_pattern(Some(s.as_ref()), Some(p.as_ref()), None, None)
            .flatten()
            .map(|q| q.object)
            .collect()
    }

    /// The quads of predicate `p` (none when the store cannot be read, as for a failed
    /// read of its quads).
    fn quads_of(&self, p: &NamedNode) -> Vec<Quad> {
        let Ok(store) = self.store_for(p.as_str()) else {
            return Vec::new();
        };
        store
            .quads_for_pattern(None, Some(p.as_ref()), None, None)
            .flatten()
            .collect()
    }

    fn graph_display(&self, g: &GraphName) -> String {
        match g {
            GraphName::NamedNode(n) => self
                .sources()
                .iter()
                .find(|s| s.graph == n.as_str())
                .map(|s| s.display.clone())
                .unwrap_or_else(|| n.as_str().to_string()),
            _ => "<store>".into(),
        }
    }

    /// A numeric property: None when absent, Err when not a number or given twice.
    fn num_prop(&self, s: &NamedOrBlankNode, local: &'static str) -> Result<Option<f64>, Problem> {
        let vals = self.objects_of(s, &asm(local));
        match vals.as_slice() {
            [] => Ok(None),
            [v] => number(v).map(Some).ok_or_else(|| Problem {
                message: format!("asm:{local} is not a number: {v}"),
                property: Some(local),
            }),
            _ => Err(Problem {
                message: format!("asm:{local} is given {} times", vals.len()),
                property: Some(local),
            }),
        }
    }

    /// A pose node (`asm:x` .. `asm:qw`, defaults 0 and the identity rotation).
    fn pose_of(&self, node: &Term) -> Result<Pose, Vec<Problem>> {
        let Some(s) = subject_of(node) else {
            return Err(vec![Problem {
                message: "the pose is not a node".into(),
                property: Some("pose"),
            }]);
        };
        let mut problems = Vec::new();
        let mut get = |l: &'static str, d: f64| match self.num_prop(&s, l) {
            Ok(v) => v.unwrap_or(d),
            Err(p) => {
                problems.push(p);
                d
            }
        };
        let (x, y, z) = (get("x", 0.0), get("y", 0.0), get("z", 0.0));
        let (qx, qy, qz, qw) = (
            get("qx", 0.0),
            get("qy", 0.0),
            get("qz", 0.0),
            get("qw", 1.0),
        );
        for (l, v) in [("x", x), ("y", y), ("z", z)] {
            if v.abs() > crate::mission::Placement::MAX_OFFSET {
                problems.push(Problem {
                    message: format!(
                        "asm:{l} {v} is beyond the limit of {} mm",
                        crate::mission::Placement::MAX_OFFSET
                    ),
                    property: Some(l),
                });
            }
        }
        let q = Quaternion::new(qw, qx, qy, qz);
        if q.norm().is_nan() || q.norm() <= 1e-9 {
            problems.push(Problem {
                message: "the pose's quaternion is zero".into(),
                property: Some("qw"),
            });
        }
        if !problems.is_empty() {
            return Err(problems);
        }
        Ok(Pose::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_quaternion(q),
        ))
    }

    fn direction_of(&self, t: &Term) -> Option<Vector3<f64>> {
        let Term::NamedNode(n) = t else { return None };
        let i = DIR_NAMES.iter().position(|d| vocab::asm(d) == n.as_str())?;
        Some(Vector3::from(DIRECTIONS[i]))
    }

    /// Every `asm:shape` of the store, read (and checked) into a [`ShapeRecord`].
    pub fn shapes(&self) -> Vec<ShapeRecord> {
        let shape = asm("shape");
        let mut out = Vec::new();
        let quads = self.quads_of(&shape);
        for q in quads {
            let part_type = match &q.subject {
                NamedOrBlankNode::NamedNode(n) => n.as_str().to_string(),
                other => other.to_string(),
            };
            let file = self.graph_display(&q.graph_name);
            let (spec, problems) = match self.read_shape(&q.object) {
                Ok(s) => {
                    let errs = s.validate();
                    if errs.is_empty() {
                        (Ok(s), Vec::new())
                    } else {
                        let ps: Vec<Problem> = errs.iter().map(problem_of).collect();
                        (Err(ps.iter().map(|p| p.message.clone()).collect()), ps)
                    }
                }
                Err(ps) => (Err(ps.iter().map(|p| p.message.clone()).collect()), ps),
            };
            out.push(ShapeRecord {
                part_type,
                file,
                spec,
                problems,
            });
        }
        out.sort_by(|a, b| a.part_type.cmp(&b.part_type));
        out
    }

    fn read_shape(&self, node: &Term) -> Result<ShapeSpec, Vec<Problem>> {
        let Some(s) = subject_of(node) else {
            return Err(vec![Problem {
                message: "asm:shape must be a shape node, not a literal".into(),
                property: None,
            }]);
        };
        let types: Vec<String> = self
            .objects_of(&s, &NamedNode::new_unchecked(vocab::RDF_TYPE))
            .iter()
            .filter_map(|t| match t {
                Term::NamedNode(n) => Some(local_name(n.as_str()).to_string()),
                _ => None,
            })
            .collect();
        let kinds = ["Cylinder", "Cuboid", "Capsule", "Cone", "ConvexHull"];
        let Some(kind) = types.iter().find(|t| kinds.contains(&t.as_str())) else {
            return Err(vec![Problem {
                message: "the shape has no primitive type (a asm:Cylinder, asm:Cuboid, asm:Capsule, asm:Cone or asm:ConvexHull)".into(),
                property: None,
            }]);
        };
        let mut problems = Vec::new();
        let mut need = |l: &'static str| -> f64 {
            match self.num_prop(&s, l) {
                Ok(Some(v)) => v,
                Ok(None) => {
                    problems.push(Problem {
                        message: format!(
                            "the {} has no asm:{l}",
                            kind.to_lowercase().replace("convexhull", "convex hull")
                        ),
                        property: None,
                    });
                    f64::NAN
                }
                Err(p) => {
                    problems.push(p);
                    f64::NAN
                }
            }
        };
        let primitive = match kind.as_str() {
            "Cylinder" => Primitive::Cylinder {
                radius: need("radius"),
                height: need("height"),
            },
            "Capsule" => Primitive::Capsule {
                radius: need("radius"),
                height: need("height"),
            },
            "Cone" => Primitive::Cone {
                radius: need("radius"),
                height: need("height"),
            },
            "Cuboid" => Primitive::Cuboid {
                width: need("width"),
                length: need("length"),
                height: need("height"),
            },
            _ => {
                let mut points = Vec::new();
                for p in self.objects_of(&s, &asm("point")) {
                    match self.pose_of(&p) {
                        Ok(pose) => points.push(Point3::from(pose.translation.vector)),
                        Err(ps) => problems.extend(ps),
                    }
                }
                Primitive::ConvexHull { points }
            }
        };
        let mut spec = ShapeSpec::new(primitive);
        if let Some(p) = self.objects_of(&s, &asm("pose")).first() {
            match self.pose_of(p) {
                Ok(pose) => spec.pose = pose,
                Err(ps) => problems.extend(ps),
            }
        }
        if let Some(a) = self.objects_of(&s, &asm("axis")).first() {
            match self.direction_of(a) {
                Some(v) => spec.axis = v,
                None => problems.push(Problem {
                    message: format!("asm:axis {a} is not one of asm:posX ... asm:negZ"),
                    property: Some("axis"),
                }),
            }
        }
        if problems.is_empty() {
            Ok(spec)
        } else {
            Err(problems)
        }
    }

    /// Where each part's `asm:placement` is written: the mission line for a mission's
    /// `placement:`, else the Turtle file (and line, when found).
    fn placement_locations(&self) -> HashMap<String, Location> {
        let mut out = HashMap::new();
        let mut texts: HashMap<String, Option<String>> = HashMap::new();
        let pred = asm("placement");
        for q in self.quads_of(&pred) {
            let NamedOrBlankNode::NamedNode(p) = &q.subject else {
                continue;
            };
            let t = TripleRef::new(q.subject.as_ref(), pred.as_ref(), q.object.as_ref());
            let loc = match self.provenance.get(t) {
                Some(l) => l,
                None => {
                    let file = self.graph_display(&q.graph_name);
                    texts
                        .entry(file.clone())
                        .or_insert_with(|| read_source(self, &file))
                        .as_deref()
                        .and_then(|text| {
                            locate(text, self.prefixes(), p.as_str(), "placement", None)
                        })
                        .map(|(l, c)| Location::new(&file, l, c))
                        .unwrap_or_else(|| Location::file_only(&file))
                }
            };
            out.insert(p.as_str().to_string(), loc);
        }
        out
    }

    /// Every part's `asm:placement` (part IRI -> pose), with the problems found.
    fn placements(&self) -> (HashMap<String, Pose>, Vec<BadPlacement>) {
        let mut ok = HashMap::new();
        let mut bad = Vec::new();
        let quads = self.quads_of(&asm("placement"));
        for q in quads {
            let NamedOrBlankNode::NamedNode(p) = &q.subject else {
                continue;
            };
            match self.pose_of(&q.object) {
                Ok(pose) => {
                    ok.insert(p.as_str().to_string(), pose);
                }
                Err(ps) => bad.push((
                    p.as_str().to_string(),
                    self.graph_display(&q.graph_name),
                    ps,
                )),
            }
        }
        (ok, bad)
    }

    /// Adds triples to the geometry graph, each with its origin.
    fn add_geometry(&mut self, triples: Vec<(Triple, String)>) -> Result<(), KbError> {
        let g = NamedNode::new_unchecked(GEOMETRY_GRAPH);
        let quads: Vec<Quad> = triples
            .iter()
            .map(|(t, _)| t.clone().in_graph(g.clone()))
            .collect();
        super::bulk_insert(&self.store, quads)?;
        for (t, origin) in triples {
            self.provenance.insert(t, Location::file_only(origin));
        }
        Ok(())
    }

    /// Removes the triples of `pred` (or all, when None) from the geometry graph.
    fn clear_geometry(&mut self, pred: Option<&NamedNode>) -> Result<(), KbError> {
        let g = NamedNode::new_unchecked(GEOMETRY_GRAPH);
        let quads: Vec<Quad> = self
            .store
            .quads_for_pattern(
                None,
                pred.map(|p| p.as_ref()),
                None,
                Some(GraphNameRef::NamedNode(g.as_ref())),
            )
            .flatten()
            .collect();
        for q in quads {
            self.provenance.remove(&Triple::new(
                q.subject.clone(),
                q.predicate.clone(),
                q.object.clone(),
            ));
            self.store
                .remove(&q)
                .map_err(|e| KbError::Store(e.to_string()))?;
        }
        Ok(())
    }
}

fn problem_of(e: &ShapeError) -> Problem {
    Problem {
        message: e.to_string(),
        property: e.property(),
    }
}

fn short(kb: &KnowledgeBase, iri: &str) -> String {
    vocab::compact(iri, kb.mission().map(|m| m.namespace.as_str()))
}

/// Adds the features inferred from shapes to the geometry graph (replacing the
/// grounding's earlier facts). Call before `materialize`.
pub fn ground(kb: &mut KnowledgeBase) -> Result<Grounding, KbError> {
    kb.clear_geometry(None)?;
    let has_feature = asm("hasFeature");
    let mut triples: Vec<(Triple, String)> = Vec::new();
    let mut features = Vec::new();
    for rec in kb.shapes() {
        let Ok(spec) = &rec.spec else { continue };
        let t = NamedNode::new_unchecked(rec.part_type.as_str());
        let ts: NamedOrBlankNode = t.clone().into();
        if !kb.objects_of(&ts, &has_feature).is_empty() {
            continue; // declared features win
        }
        for (i, f) in spec.inferred_features().into_iter().enumerate() {
            let node = NamedNode::new_unchecked(format!(
                "{GEOMETRY_NS}{}-shape-{}",
                local_name(&rec.part_type),
                i
            ));
            let origin = format!(
                "geometry: {} of {} ({}) gives a {} of diameter {} and length {}",
                spec.describe(),
                short(kb, &rec.part_type),
                rec.file,
                f.kind.class(),
                geometry::num(f.diameter),
                geometry::num(f.length)
            );
            let mut add = |s: &NamedNode, p: NamedNode, o: Term| {
                triples.push((Triple::new(s.clone(), p, o), origin.clone()));
            };
            add(&t, has_feature.clone(), node.clone().into());
            add(
                &node,
                NamedNode::new_unchecked(vocab::RDF_TYPE),
                asm(f.kind.class()).into(),
            );
            add(&node, asm("diameter"), decimal(f.diameter));
            add(&node, asm("length"), decimal(f.length));
            if let Some(d) = geometry::axis_aligned(&f.axis) {
                add(&node, asm("axis"), asm(DIR_NAMES[d]).into());
            }
            features.push(ShapeFeature {
                part_type: rec.part_type.clone(),
                feature: node.as_str().to_string(),
                class: f.kind.class().to_string(),
                diameter: f.diameter,
                length: f.length,
                computation: origin,
            });
        }
    }
    kb.add_geometry(triples)?;
    Ok(Grounding {
        features,
        ..Grounding::default()
    })
}

fn model_objects(model: &Model, pred: &str) -> HashMap<String, Vec<String>> {
    let mut m: HashMap<String, Vec<String>> = HashMap::new();
    for row in model.facts(&Pred::iri(&vocab::asm(pred))) {
        if let (RTerm::Iri(s), RTerm::Iri(o)) = (&row[0], &row[1]) {
            m.entry(s.to_string()).or_default().push(o.to_string());
        }
    }
    for v in m.values_mut() {
        v.sort();
    }
    m
}

/// Casts every attachment's moving part along its effective approach (and its
/// alternative approach, when the rules give one). Pure: writes nothing.
pub fn casts(kb: &KnowledgeBase, model: &Model) -> Grounding {
    let mut out = Grounding::default();
    let Some(info) = kb.mission() else {
        return out;
    };
    let ns = info.namespace.clone();
    let (placements, _) = kb.placements();
    if !info
        .parts
        .iter()
        .any(|(id, _)| placements.contains_key(&format!("{ns}{id}")))
    {
        // nothing placed: nothing to cast (the common case, kept cheap)
        out.ungrounded = info.parts.iter().map(|(p, _)| p.clone()).collect();
        return out;
    }
    let mut texts: HashMap<String, Option<String>> = HashMap::new();
    let shapes: HashMap<String, (ShapeSpec, Solid, String)> = kb
        .shapes()
        .into_iter()
        .filter_map(|r| {
            let spec = r.spec.ok()?;
            let solid = spec.build().ok()?;
            let at = texts
                .entry(r.file.clone())
                .or_insert_with(|| read_source(kb, &r.file))
                .as_deref()
                .and_then(|t| locate(t, kb.prefixes(), &r.part_type, "shape", None))
                .map(|(l, _)| format!("{}:{l}", r.file))
                .unwrap_or_else(|| r.file.clone());
            Some((r.part_type, (spec, solid, at)))
        })
        .collect();
    let placed_at = kb.placement_locations();
    // the scene: every mission part with a shape (through its type) and a placement
    let mut index: HashMap<String, usize> = HashMap::new();
    let mut bodies: Vec<(Solid, Pose)> = Vec::new();
    let mut names: Vec<String> = Vec::new();
    let mut described: Vec<String> = Vec::new();
    for (id, ty) in &info.parts {
        let iri = format!("{ns}{id}");
        match (shapes.get(ty), placements.get(&iri)) {
            (Some((spec, solid, at)), Some(pose)) => {
                index.insert(id.clone(), bodies.len());
                bodies.push((solid.clone(), *pose));
                names.push(id.clone());
                let placed = placed_at
                    .get(&iri)
                    .map(|l| format!("; placed at {l}"))
                    .unwrap_or_default();
                described.push(format!(
                    "{}: {} at {at}{placed}",
                    short(kb, ty),
                    spec.describe()
                ));
            }
            _ => out.ungrounded.push(id.clone()),
        }
    }
    let scene = Scene::new(&bodies);
    let approach = model_objects(model, "effectiveApproach");
    let alternative = model_objects(model, "alternativeApproach");
    let mut queries = Vec::new();
    let mut meta = Vec::new();
    for (i, a) in info.attachments.iter().enumerate() {
        let parts = &info.attachment_parts[i];
        let Some(moving) = parts.first().and_then(|m| index.get(m)) else {
            continue;
        };
        let passive: Vec<usize> = parts[1..]
            .iter()
            .filter_map(|p| index.get(p).copied())
            .collect();
        let iri = format!("{ns}{a}");
        for (effective, map) in [(true, &approach), (false, &alternative)] {
            for d in map.get(&iri).into_iter().flatten() {
                let Some(v) = kb.direction_of(&Term::NamedNode(NamedNode::new_unchecked(d))) else {
                    continue;
                };
                queries.push(ApproachQuery {
                    moving: *moving,
                    passive: passive.clone(),
                    direction: v,
                });
                meta.push((a.clone(), *moving, effective, v));
            }
        }
    }
    let results = geometry::blocked_approaches(&scene, &queries);
    for ((a, moving, effective, v), r) in meta.into_iter().zip(results) {
        let dir = geometry::axis_aligned(&v)
            .map(|d| DIR_LABELS[d].to_string())
            .unwrap_or_else(|| format!("{v:?}"));
        let m = &names[moving];
        let blockers: Vec<String> = r.blockers.iter().map(|b| names[*b].clone()).collect();
        let mates: Vec<String> = r.mates.iter().map(|b| names[*b].clone()).collect();
        let computation = format!(
            "geometry: cast of {m} ({}) along {dir} into its placement{}",
            described[moving],
            if blockers.is_empty() {
                " is free".to_string()
            } else {
                format!(
                    " hits {}",
                    r.blockers
                        .iter()
                        .map(|b| format!("{} ({})", names[*b], described[*b]))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            }
        );
        if effective {
            for b in &blockers {
                out.blocks.push(DerivedBlock {
                    attachment: a.clone(),
                    part: b.clone(),
                    computation: computation.clone(),
                    moving: m.clone(),
                    direction: dir.clone(),
                });
            }
        }
        out.casts.push(CastRecord {
            attachment: a,
            moving: m.clone(),
            direction: dir,
            effective,
            blockers,
            mates,
            computation,
        });
    }
    out.blocks.sort();
    out.blocks
        .dedup_by(|a, b| a.attachment == b.attachment && a.part == b.part);
    out
}

/// The blocked-by relations derived from geometry (for merging with the declared ones).
pub fn derived_blocked_by(kb: &KnowledgeBase, model: &Model) -> Vec<DerivedBlock> {
    casts(kb, model).blocks
}

/// Writes the derived blocked-by relations as `asm:derivedBlockedBy` triples into the
/// geometry graph, each with its computation as origin (replacing earlier ones).
pub fn ground_blocks(kb: &mut KnowledgeBase, model: &Model) -> Result<Grounding, KbError> {
    let pred = asm("derivedBlockedBy");
    kb.clear_geometry(Some(&pred))?;
    let g = casts(kb, model);
    let Some(info) = kb.mission() else {
        return Ok(g);
    };
    let ns = info.namespace.clone();
    let triples = g
        .blocks
        .iter()
        .map(|b| {
            (
                Triple::new(
                    NamedNode::new_unchecked(format!("{ns}{}", b.attachment)),
                    pred.clone(),
                    NamedNode::new_unchecked(format!("{ns}{}", b.part)),
                ),
                b.computation.clone(),
            )
        })
        .collect();
    kb.add_geometry(triples)?;
    Ok(g)
}

/// Grounds the derived blocked-by relations as facts ([`ground_blocks`]), evaluates the
/// rules again when there are any (so that they become must-precede links, see
/// `rules/geometry.dl`), and compares them with the declared ones ([`compare_blocked_by`]).
/// Without placements nothing is derived and `model` is returned as it is.
pub fn merge_blocks(
    kb: &mut KnowledgeBase,
    program: &Program,
    limits: &Limits,
    model: Model,
) -> Result<(Model, Grounding, Vec<Diagnostic>), ReasonError> {
    let g = ground_blocks(kb, &model).map_err(ReasonError::Kb)?;
    let model = if g.blocks.is_empty() {
        model
    } else {
        kb.materialize(program, limits)?
    };
    let warnings = compare_blocked_by(kb, &model, &g);
    Ok((model, g, warnings))
}

/// Compares derived and declared blocked-by relations and warns where they disagree.
///
/// Geometry judges a pair (attachment `a`, part `p`) only when `a`'s moving part and `p` both
/// have a shape and a placement, and `p` is not joined to the moving part by another
/// attachment (then `p` travels with it, and the relation orders a subassembly, which a
/// cast of the moving part alone cannot judge: the end cap on the shaft). Warnings:
/// - `geometry-blocked-by-unconfirmed`: declared, but the cast finds the part clear;
/// - `geometry-order-conflict`: derived, and the declared relations order an attachment
///   of the part before this one (the merged relations form a precedence cycle);
/// - `geometry-blocked-by-undeclared`: derived, not declared and not implied by the
///   declared order (merged, it changes the plan).
///
/// A derived relation that the declared ones imply (a already precedes every other
/// attachment of p) is agreement, not a warning.
pub fn compare_blocked_by(kb: &KnowledgeBase, model: &Model, g: &Grounding) -> Vec<Diagnostic> {
    let Some(info) = kb.mission() else {
        return Vec::new();
    };
    let ns = info.namespace.as_str();
    let strip = |s: &str| s.strip_prefix(ns).map(str::to_string);
    // a set, not a scan of the list per part (200,000 ungrounded parts were quadratic)
    let ungrounded: HashSet<&str> = g.ungrounded.iter().map(|u| u.as_str()).collect();
    let grounded: HashSet<&str> = info
        .parts
        .iter()
        .map(|(p, _)| p.as_str())
        .filter(|p| !ungrounded.contains(p))
        .collect();
    let att_index: HashMap<&str, usize> = info
        .attachments
        .iter()
        .enumerate()
        .map(|(i, a)| (a.as_str(), i))
        .collect();
    // declared blocked-by (a, p) with where it was written
    let blocked_by = NamedNode::new_unchecked(vocab::asm("blockedBy"));
    let mut declared: Vec<(String, String, Location)> = Vec::new();
    for row in model.facts(&Pred::iri(&vocab::asm("blockedBy"))) {
        let (RTerm::Iri(a), RTerm::Iri(p)) = (&row[0], &row[1]) else {
            continue;
        };
        let (Some(a_id), Some(p_id)) = (strip(a), strip(p)) else {
            continue;
        };
        let loc = kb
            .mission_provenance()
            .get(TripleRef::new(
                NamedNodeRef::new_unchecked(a),
                blocked_by.as_ref(),
                NamedNodeRef::new_unchecked(p),
            ))
            .unwrap_or_else(|| Location::file_only(&info.file));
        declared.push((a_id, p_id, loc));
    }
    declared.sort_by(|x, y| (&x.0, &x.1).cmp(&(&y.0, &y.1)));
    // part -> the attachments involving it, in mission order
    let mut by_part: HashMap<&str, Vec<usize>> = HashMap::new();
    for (i, ps) in info.attachment_parts.iter().enumerate() {
        for q in ps {
            let v = by_part.entry(q.as_str()).or_default();
            if v.last() != Some(&i) {
                v.push(i);
            }
        }
    }
    let involving = |p: &str| -> Vec<usize> { by_part.get(p).cloned().unwrap_or_default() };
    let declared_set: HashSet<(&str, &str)> = declared
        .iter()
        .map(|(a, p, _)| (a.as_str(), p.as_str()))
        .collect();
    // the declared order (as rules/precedence.dl has it): `a` blocked-by `p` puts `a`
    // before every other attachment involving `p`; each link remembers its relation
    let n = info.attachments.len();
    let mut succ: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
    for (k, (a, p, _)) in declared.iter().enumerate() {
        let Some(&i) = att_index.get(a.as_str()) else {
            continue;
        };
        for j in involving(p) {
            if j != i {
                succ[i].push((j, k));
            }
        }
    }
    // the declared relations along a shortest path of links from -> to
    let path = |from: usize, to: usize| -> Option<Vec<usize>> {
        let mut prev: Vec<Option<(usize, usize)>> = vec![None; n];
        let mut seen = vec![false; n];
        let mut queue = std::collections::VecDeque::from([from]);
        seen[from] = true;
        while let Some(x) = queue.pop_front() {
            for &(y, k) in &succ[x] {
                if seen[y] {
                    continue;
                }
                seen[y] = true;
                prev[y] = Some((x, k));
                if y == to {
                    let mut rels = Vec::new();
                    let mut at = to;
                    while let Some((x, k)) = prev[at] {
                        rels.push(k);
                        at = x;
                        if at == from {
                            break;
                        }
                    }
                    rels.reverse();
                    return Some(rels);
                }
                queue.push_back(y);
            }
        }
        None
    };
    // `p` joined to `m` by an attachment other than `ai`
    let joined = |m: &str, p: &str, ai: usize| -> bool {
        by_part
            .get(m)
            .into_iter()
            .flatten()
            .any(|&j| j != ai && info.attachment_parts[j].iter().any(|q| q == p))
    };
    let mut out = Vec::new();
    let effective: HashMap<&str, &CastRecord> = g
        .casts
        .iter()
        .filter(|c| c.effective)
        .map(|c| (c.attachment.as_str(), c))
        .collect();
    for (a, p, loc) in &declared {
        let (Some(cast), Some(&ai)) = (effective.get(a.as_str()), att_index.get(a.as_str())) else {
            continue;
        };
        if !grounded.contains(p.as_str())
            || cast.blockers.iter().any(|b| b == p)
            || joined(&cast.moving, p, ai)
        {
            continue;
        }
        let why = if cast.mates.iter().any(|m| m == p) {
            format!("{} penetrates {p} at its final pose (a mate)", cast.moving)
        } else {
            format!("{p} is clear of the swept shape")
        };
        out.push(
            Diagnostic::warning(
                "geometry-blocked-by-unconfirmed",
                format!(
                    "`{a}` blocked-by `{p}` is declared at {loc}, but geometry does not derive it: {why} ({})",
                    cast.computation
                ),
            )
            .at(loc.clone())
            .hint("check the placements and shapes, or keep the declared relation if it has a reason geometry does not see"),
        );
    }
    for b in &g.blocks {
        if declared_set.contains(&(b.attachment.as_str(), b.part.as_str())) {
            continue;
        }
        let Some(&ai) = att_index.get(b.attachment.as_str()) else {
            continue;
        };
        let others: Vec<usize> = involving(&b.part)
            .into_iter()
            .filter(|&i| i != ai)
            .collect();
        let conflict = others
            .iter()
            .find_map(|&j| path(j, ai).map(|rels| (j, rels)));
        if let Some((j, rels)) = conflict {
            let chain = rels
                .iter()
                .map(|&k| {
                    let (a, p, loc) = &declared[k];
                    format!("`{a}` blocked-by `{p}` (written at {loc})")
                })
                .collect::<Vec<_>>()
                .join(", ");
            let at = rels
                .first()
                .map(|&k| declared[k].2.clone())
                .unwrap_or_else(|| info.attachment_locs[ai].clone());
            out.push(
                Diagnostic::warning(
                    "geometry-order-conflict",
                    format!(
                        "geometry derives `{}` blocked-by `{}` ({}), so `{}` must come before `{}`; but the declared relations order `{}` before `{}`: {chain}",
                        b.attachment,
                        b.part,
                        b.computation,
                        b.attachment,
                        info.attachments[j],
                        info.attachments[j],
                        b.attachment,
                    ),
                )
                .at(at)
                .hint("the merged relations form a precedence cycle: fix the placements or shapes, or the declared relations"),
            );
        } else if !others.iter().all(|&j| path(ai, j).is_some()) {
            let after: Vec<String> = others
                .iter()
                .filter(|&&j| path(ai, j).is_none())
                .map(|&j| format!("`{}`", info.attachments[j]))
                .collect();
            out.push(
                Diagnostic::warning(
                    "geometry-blocked-by-undeclared",
                    format!(
                        "geometry derives `{}` blocked-by `{}` ({}); {} neither declares nor implies it, and the planner now orders `{}` before {}",
                        b.attachment,
                        b.part,
                        b.computation,
                        info.file,
                        b.attachment,
                        after.join(", ")
                    ),
                )
                .at(info.attachment_locs[ai].clone())
                .hint(format!(
                    "declare it (`{}: {}` under relations: blocked-by) if it is right, or fix the placements or shapes",
                    b.attachment, b.part
                )),
            );
        }
    }
    out
}

/// Shapes and placements that cannot be built, located in their files.
pub fn check_shapes(kb: &KnowledgeBase) -> Vec<Diagnostic> {
    let mut out = Vec::new();
    let mut texts: HashMap<String, Option<String>> = HashMap::new();
    let mut text_of = |file: &str| -> Option<String> {
        texts
            .entry(file.to_string())
            .or_insert_with(|| read_source(kb, file))
            .clone()
    };
    for rec in kb.shapes() {
        for p in &rec.problems {
            let loc = text_of(&rec.file)
                .and_then(|t| locate(&t, kb.prefixes(), &rec.part_type, "shape", p.property))
                .map(|(l, c)| Location::new(&rec.file, l, c))
                .unwrap_or_else(|| Location::file_only(&rec.file));
            out.push(
                Diagnostic::error(
                    "bad-shape",
                    format!("the shape of {}: {}", short(kb, &rec.part_type), p.message),
                )
                .at(loc)
                .hint(
                    "give every dimension as a positive number of mm (see ontology/geometry.ttl)",
                ),
            );
        }
    }
    let (_, bad) = kb.placements();
    for (part, file, problems) in bad {
        for p in problems {
            let loc = text_of(&file)
                .and_then(|t| locate(&t, kb.prefixes(), &part, "placement", p.property))
                .map(|(l, c)| Location::new(&file, l, c))
                .unwrap_or_else(|| Location::file_only(&file));
            out.push(
                Diagnostic::error(
                    "bad-placement",
                    format!("the placement of {}: {}", short(kb, &part), p.message),
                )
                .at(loc)
                .hint("a placement is a pose node with asm:x, asm:y, asm:z (mm) and a unit quaternion asm:qx .. asm:qw"),
            );
        }
    }
    out
}

fn read_source(kb: &KnowledgeBase, display: &str) -> Option<String> {
    let src = kb.sources().iter().find(|s| s.display == display)?;
    let path: PathBuf = match src.role {
        Role::User => PathBuf::from(display),
        _ => kb.home().join(display),
    };
    let path = if path.exists() {
        path
    } else {
        Path::new(display).to_path_buf()
    };
    std::fs::read_to_string(path).ok()
}

/// Line and column of `property` (`asm:radius`) in the statement of `subject` that holds
/// `anchor` (`asm:shape`); of the anchor when the property is None or not found.
fn locate(
    text: &str,
    prefixes: &[(String, String)],
    subject: &str,
    anchor: &str,
    property: Option<&str>,
) -> Option<(usize, usize)> {
    let mut pre = prefixes.to_vec();
    pre.extend(read_prefixes(text));
    let (start, _) = super::load::locate_term(text, &pre, subject)?;
    let lines: Vec<&str> = text.lines().collect();
    let find = |needle: &str, from: usize| -> Option<(usize, usize)> {
        let iri = vocab::asm(needle);
        for (i, line) in lines.iter().enumerate().skip(from - 1).take(60) {
            if let Some((_, c)) = super::load::locate_term(line, &pre, &iri) {
                return Some((i + 1, c));
            }
        }
        None
    };
    let at_anchor = find(anchor, start).unwrap_or((start, 1));
    match property {
        Some(p) => Some(find(p, at_anchor.0).unwrap_or(at_anchor)),
        None => Some(at_anchor),
    }
}

fn read_prefixes(text: &str) -> Vec<(String, String)> {
    text.lines()
        .filter_map(|l| {
            let l = l.trim();
            let rest = l
                .strip_prefix("@prefix")
                .or_else(|| l.strip_prefix("PREFIX"))?;
            let (name, iri) = rest.trim().split_once(':')?;
            let iri = iri.trim().strip_prefix('<')?.split_once('>')?.0;
            Some((name.trim().to_string(), iri.to_string()))
        })
        .collect()
}
