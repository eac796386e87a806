//! Geometry grounding: part shapes as primitives with dimensions, poses, features
//! inferred from shapes, and the swept-shape casts that give blocked approaches.
//!
//! Plain Rust values only (no RDF): `kb::geometry` reads shapes and placements from the
//! store into these types and writes the results back as facts with their origins.
//!
//! Conventions (see ontology/geometry.ttl):
//! - lengths in millimetres; poses are `Isometry3<f64>` (part frame -> assembly frame for
//!   placements, shape frame -> part frame for a shape's own pose);
//! - a cylinder, capsule or cone runs along its `axis` (default +z of the shape frame),
//!   centred on the shape frame's origin; a cone's apex is at +height/2;
//! - a cuboid is `width` along x, `length` along y, `height` along z, centred;
//! - a capsule's `height` is its total length, caps included.
//!
//! parry3d works in `f32`; poses are converted at this boundary.
//!
//! # Internals
//!
//! shapes (parry3d primitives from the dimensions of `asm:shape`) and poses (nalgebra
//! isometries), features inferred from shapes, and swept-shape casts through a BVH
//! broad phase (`geometry`, plain values); `kb::geometry` reads shapes and placements
//! (`asm:placement`, from the mission or from Turtle) and writes what it derives as
//! facts whose origin is the computation (moving part, approach, parts hit, their
//! shapes' and placements' source lines). Every command that reasons over a mission
//! (`Workspace::reason`) runs, after the first evaluation (which gives the
//! approaches), `kb::geometry::merge_blocks`: the casts give `asm:derivedBlockedBy`;
//! when there are any, the rules run again, and `rules/geometry.dl` turns them into
//! `must_precede_via` links exactly as `rules/precedence.dl` does for the declared
//! `asm:blockedBy`. `kb::problem` builds the planner's must-precede links from both,
//! each located at its declared line or, for a relation only geometry gives, at the
//! cast (so cycle errors, contingencies and `explain` name where each came from). A
//! mission without placements derives nothing, and no second evaluation happens.
//! Derived and declared *disagree* (warnings, printed with the other warnings by
//! `plan`, `check` and every reasoning command, and listed by `asmkb geometry`) only on
//! pairs geometry can judge: the attachment's moving part and the part both have a
//! shape and a placement, and the part is not joined to the moving part by another
//! attachment (then it travels with it and the relation orders a subassembly, as the
//! shaft's end cap). Then a declared relation the cast does not confirm is
//! `geometry-blocked-by-unconfirmed`; a derived one against the declared order (the
//! merged links form a cycle, and `plan` fails naming both) is
//! `geometry-order-conflict`; a derived one neither declared nor implied by the
//! declared order (merged, it changes the plan) is `geometry-blocked-by-undeclared`. A
//! derived relation the declared order already implies is agreement.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::partitioning::{Bvh, BvhBuildStrategy};
use parry3d::query::{self, ShapeCastOptions};
use parry3d::shape::SharedShape;

/// A rigid transform in millimetres.
pub type Pose = Isometry3<f64>;

/// Penetration deeper than this (mm) at the final pose makes a part a mate of the moving
/// part (it passes through a hole the primitive shapes do not model); touching is not.
pub const MATE_DEPTH: f64 = 0.01;
/// An impact closer than this (mm) to the final pose is the final contact, not a block.
pub const FINAL_CONTACT: f64 = 0.01;

/// The primitive of a part type's shape, with its dimensions.
#[derive(Debug, Clone, PartialEq)]
pub enum Primitive {
    Cylinder {
        radius: f64,
        height: f64,
    },
    Cuboid {
        width: f64,
        length: f64,
        height: f64,
    },
    Capsule {
        radius: f64,
        height: f64,
    },
    Cone {
        radius: f64,
        height: f64,
    },
    ConvexHull {
        points: Vec<Point3<f64>>,
    },
}

impl Primitive {
    /// The primitive's name as in the ontology (`asm:Cylinder` -> "cylinder").
    pub fn kind(&self) -> &'static str {
        match self {
            Primitive::Cylinder { .. } => "cylinder",
            Primitive::Cuboid { .. } => "cuboid",
            Primitive::Capsule { .. } => "capsule",
            Primitive::Cone { .. } => "cone",
            Primitive::ConvexHull { .. } => "convex hull",
        }
    }
}

/// A part type's shape: a primitive placed in the part type's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeSpec {
    pub primitive: Primitive,
    /// The shape frame in the part type's frame (identity unless the shape has an `asm:pose`).
    pub pose: Pose,
    /// The axis of a cylinder, capsule or cone in the shape frame (default +z).
    pub axis: Vector3<f64>,
}

/// Why a shape cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    #[error("{name} of the {kind} must be a positive number of millimetres, not {value}")]
    NotPositive {
        kind: &'static str,
        name: &'static str,
        value: f64,
    },
    #[error("the capsule's height {height} is less than its diameter {diameter}")]
    CapsuleTooShort { height: f64, diameter: f64 },
    #[error("a convex hull needs at least 4 points not all in one plane ({points} given)")]
    DegenerateHull { points: usize },
    #[error("the axis of the {kind} is the zero vector")]
    ZeroAxis { kind: &'static str },
}

impl ShapeError {
    /// The dimension property at fault (`radius`, `height`, ...), to locate it in a file.
    pub fn property(&self) -> Option<&'static str> {
        match self {
            ShapeError::NotPositive { name, .. } => Some(name),
            ShapeError::CapsuleTooShort { .. } => Some("height"),
            ShapeError::DegenerateHull { .. } => Some("point"),
            ShapeError::ZeroAxis { .. } => Some("axis"),
        }
    }
}

/// A built shape: the parry3d shape and where its own frame sits in the part frame.
#[derive(Clone)]
pub struct Solid {
    pub shape: SharedShape,
    /// The same shape shrunk by [`MATE_DEPTH`] on every side: it touches another shape only
    /// where the full shape penetrates it, so touching and sliding along faces are not hits.
    pub shrunk: SharedShape,
    /// parry's frame (axial shapes along its y) in the part type's frame.
    pub local: Isometry3<f32>,
}

impl std::fmt::Debug for Solid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Solid").field("local", &self.local).finish()
    }
}

fn positive(kind: &'static str, name: &'static str, value: f64) -> Result<f32, ShapeError> {
    if value.is_finite() && value > 0.0 {
        Ok(value as f32)
    } else {
        Err(ShapeError::NotPositive { kind, name, value })
    }
}

/// The rotation that takes +y (parry's axis) to `axis`.
fn y_to(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    let a = axis.normalize();
    let y = Vector3::y();
    UnitQuaternion::rotation_between(&y, &a).unwrap_or_else(|| {
        // antiparallel: half a turn about x
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

impl ShapeSpec {
    pub fn new(primitive: Primitive) -> Self {
        ShapeSpec {
            primitive,
            pose: Pose::identity(),
            axis: Vector3::z(),
        }
    }

    /// Checks every dimension; returns every problem.
    pub fn validate(&self) -> Vec<ShapeError> {
        let kind = self.primitive.kind();
        let mut out = Vec::new();
        let mut check = |name: &'static str, v: f64| {
            if let Err(e) = positive(kind, name, v) {
                out.push(e);
            }
        };
        match &self.primitive {
            Primitive::Cylinder { radius, height } | Primitive::Cone { radius, height } => {
                check("radius", *radius);
                check("height", *height);
            }
            Primitive::Capsule { radius, height } => {
                check("radius", *radius);
                check("height", *height);
                if out.is_empty() && *height < 2.0 * radius {
                    out.push(ShapeError::CapsuleTooShort {
                        height: *height,
                        diameter: 2.0 * radius,
                    });
                }
            }
            Primitive::Cuboid {
                width,
                length,
                height,
            } => {
                check("width", *width);
                check("length", *length);
                check("height", *height);
            }
            Primitive::ConvexHull { points } => {
                let finite = points
                    .iter()
                    .all(|p| p.coords.iter().all(|c| c.is_finite()));
                if !finite || points.len() < 4 || !spans_volume(points) {
                    out.push(ShapeError::DegenerateHull {
                        points: points.len(),
                    });
                }
            }
        }
        let axial = matches!(
            self.primitive,
            Primitive::Cylinder { .. } | Primitive::Capsule { .. } | Primitive::Cone { .. }
        );
        if axial && (self.axis.norm().is_nan() || self.axis.norm() <= 1e-9) {
            out.push(ShapeError::ZeroAxis { kind });
        }
        out
    }

    /// Builds the parry3d shape (the first problem found, if any).
    pub fn build(&self) -> Result<Solid, ShapeError> {
        if let Some(e) = self.validate().into_iter().next() {
            return Err(e);
        }
        let (shape, rot) = self.parry(0.0)?;
        // shrink by MATE_DEPTH, keeping at least a sliver of every dimension
        let (shrunk, _) = self.parry(MATE_DEPTH)?;
        let local = self.pose * Isometry3::from_parts(Translation3::identity(), rot);
        Ok(Solid {
            shape,
            shrunk,
            local: local.cast(),
        })
    }

    /// The parry3d shape with every side moved in by `by` mm (never below a sliver).
    fn parry(&self, by: f64) -> Result<(SharedShape, UnitQuaternion<f64>), ShapeError> {
        let less = |v: f64| (v - by).max(v * 0.5) as f32;
        Ok(match &self.primitive {
            Primitive::Cylinder { radius, height } => (
                SharedShape::cylinder(less(*height / 2.0), less(*radius)),
                y_to(&self.axis),
            ),
            Primitive::Cone { radius, height } => (
                SharedShape::cone(less(*height / 2.0), less(*radius)),
                y_to(&self.axis),
            ),
            Primitive::Capsule { radius, height } => (
                SharedShape::capsule_y(((*height - 2.0 * radius) / 2.0) as f32, less(*radius)),
                y_to(&self.axis),
            ),
            Primitive::Cuboid {
                width,
                length,
                height,
            } => (
                SharedShape::cuboid(less(*width / 2.0), less(*length / 2.0), less(*height / 2.0)),
                UnitQuaternion::identity(),
            ),
            Primitive::ConvexHull { points } => {
                let n = points.len().max(1) as f64;
                let c = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
                let pts: Vec<parry3d::math::Point<f32>> = points
                    .iter()
                    .map(|p| {
                        let v = p.coords - c;
                        let l = v.norm();
                        let k = if l > 0.0 {
                            (l - by).max(l * 0.5) / l
                        } else {
                            1.0
                        };
                        Point3::from(c + v * k).cast()
                    })
                    .collect();
                let shape = SharedShape::convex_hull(&pts).ok_or(ShapeError::DegenerateHull {
                    points: points.len(),
                })?;
                (shape, UnitQuaternion::identity())
            }
        })
    }

    /// A short description with the dimensions (for origins and listings).
    pub fn describe(&self) -> String {
        match &self.primitive {
            Primitive::Cylinder { radius, height } => {
                format!("cylinder radius {} height {}", num(*radius), num(*height))
            }
            Primitive::Cone { radius, height } => {
                format!("cone radius {} height {}", num(*radius), num(*height))
            }
            Primitive::Capsule { radius, height } => {
                format!("capsule radius {} height {}", num(*radius), num(*height))
            }
            Primitive::Cuboid {
                width,
                length,
                height,
            } => format!(
                "cuboid {} x {} x {}",
                num(*width),
                num(*length),
                num(*height)
            ),
            Primitive::ConvexHull { points } => format!("convex hull of {} points", points.len()),
        }
    }

    /// Features a shape implies: a cylinder is a cylindrical body with its diameter and
    /// length, along the cylinder's axis in the part frame.
    pub fn inferred_features(&self) -> Vec<InferredFeature> {
        match &self.primitive {
            Primitive::Cylinder { radius, height } if self.validate().is_empty() => {
                vec![InferredFeature {
                    kind: FeatureKind::CylindricalBody,
                    diameter: 2.0 * radius,
                    length: *height,
                    axis: self.pose.rotation * self.axis.normalize(),
                    pose: self.pose,
                }]
            }
            _ => Vec::new(),
        }
    }
}

fn spans_volume(points: &[Point3<f64>]) -> bool {
    let Some(p0) = points.first() else {
        return false;
    };
    for (i, a) in points.iter().enumerate().skip(1) {
        for (j, b) in points.iter().enumerate().skip(i + 1) {
            let n = (a - p0).cross(&(b - p0));
            if n.norm() < 1e-9 {
                continue;
            }
            if points[j + 1..]
                .iter()
                .chain(points[1..i].iter())
                .any(|c| (c - p0).dot(&n).abs() > 1e-9)
            {
                return true;
            }
        }
    }
    false
}

/// A number for messages: no trailing `.0` noise.
pub fn num(v: f64) -> String {
    let r = (v * 1e6).round() / 1e6;
    format!("{r}")
}

/// The kind of a feature inferred from a shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeatureKind {
    CylindricalBody,
}

impl FeatureKind {
    /// Local name of the ontology class.
    pub fn class(self) -> &'static str {
        match self {
            FeatureKind::CylindricalBody => "CylindricalBody",
        }
    }
}

/// A feature implied by a shape.
#[derive(Debug, Clone, PartialEq)]
pub struct InferredFeature {
    pub kind: FeatureKind,
    pub diameter: f64,
    pub length: f64,
    /// Unit axis in the part frame.
    pub axis: Vector3<f64>,
    /// Centre of the feature in the part frame.
    pub pose: Pose,
}

/// The axis-aligned direction nearest to `v` when `v` is axis-aligned: (index 0..6 in the
/// order +x -x +y -y +z -z).
pub fn axis_aligned(v: &Vector3<f64>) -> Option<usize> {
    let n = v.normalize();
    DIRECTIONS
        .iter()
        .position(|d| (Vector3::from(*d) - n).norm() < 1e-6)
}

/// +x -x +y -y +z -z, as unit vectors.
pub const DIRECTIONS: [[f64; 3]; 6] = [
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, -1.0],
];

struct Placed {
    shape: SharedShape,
    shrunk: SharedShape,
    pos: Isometry3<f32>,
    aabb: Aabb,
}

/// Placed solids in the assembly frame, with a BVH over their bounding boxes.
pub struct Scene {
    placed: Vec<Placed>,
    bvh: Bvh,
    bounds: Option<Aabb>,
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scene")
            .field("bodies", &self.placed.len())
            .finish()
    }
}

/// What one cast found.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct CastResult {
    /// Bodies the moving body runs into before reaching its final pose.
    pub blockers: Vec<usize>,
    /// Bodies it penetrates at its final pose (it passes through their modelled-away holes).
    pub mates: Vec<usize>,
}

impl Scene {
    /// `bodies[i]`: the solid of body `i` and its placement (part frame -> assembly frame).
    pub fn new(bodies: &[(Solid, Pose)]) -> Scene {
        let placed: Vec<Placed> = bodies
            .iter()
            .map(|(solid, placement)| {
                let pos = placement.cast::<f32>() * solid.local;
                let aabb = solid.shape.compute_aabb(&pos);
                Placed {
                    shape: solid.shape.clone(),
                    shrunk: solid.shrunk.clone(),
                    pos,
                    aabb,
                }
            })
            .collect();
        let aabbs: Vec<Aabb> = placed.iter().map(|p| p.aabb).collect();
        let bounds = aabbs.iter().copied().reduce(|a, b| a.merged(&b));
        Scene {
            bvh: Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs),
            placed,
            bounds,
        }
    }

    pub fn len(&self) -> usize {
        self.placed.len()
    }

    pub fn is_empty(&self) -> bool {
        self.placed.is_empty()
    }

    /// Casts body `moving` along `direction` (the way it travels) from outside the whole
    /// scene into its final pose. Bodies in `exclude` (the attachment's other parts) are
    /// ignored; bodies it penetrates at its final pose are mates, not blockers.
    pub fn cast(&self, moving: usize, direction: &Vector3<f64>, exclude: &[usize]) -> CastResult {
        let mut out = CastResult::default();
        let (Some(m), Some(bounds)) = (self.placed.get(moving), self.bounds) else {
            return out;
        };
        let Some(dir) = Unit::try_new(direction.cast::<f32>(), 1e-6) else {
            return out;
        };
        // far enough that the start is clear of the whole scene along `dir`
        let extent = (bounds.maxs - bounds.mins) + (m.aabb.maxs - m.aabb.mins);
        let travel = dir.abs().dot(&extent) + 1.0;
        let back = Translation3::from(-dir.into_inner() * travel);
        let start = back * m.pos;
        let swept = m.aabb.merged(&m.shape.compute_aabb(&start));
        let mut candidates: Vec<u32> = self.bvh.intersect_aabb(&swept).collect();
        candidates.sort_unstable();
        for q in candidates {
            let q = q as usize;
            if q == moving || exclude.contains(&q) {
                continue;
            }
            let other = &self.placed[q];
            if deep_overlap(&m.aabb, &other.aabb, MATE_DEPTH as f32) && overlaps(m, other) {
                out.mates.push(q);
                continue;
            }
            if blocks(m, other, dir.into_inner(), travel) {
                out.blockers.push(q);
            }
        }
        out
    }
}

/// Do two boxes overlap by more than `depth` along every axis? (Shapes can only
/// penetrate that deep when their boxes do.)
fn deep_overlap(a: &Aabb, b: &Aabb, depth: f32) -> bool {
    (0..3).all(|i| a.maxs[i].min(b.maxs[i]) - a.mins[i].max(b.mins[i]) > depth)
}

/// Does `m`'s shrunk shape intersect `other` at its final pose? Asked both ways round,
/// and by the centres: parry3d 0.25's GJK misses some deep containments (a cylinder
/// standing inside a box, coaxial cylinders) in one argument order or both.
fn overlaps(m: &Placed, other: &Placed) -> bool {
    let a = query::intersection_test(&m.pos, m.shrunk.as_ref(), &other.pos, other.shape.as_ref());
    let b = query::intersection_test(&other.pos, other.shape.as_ref(), &m.pos, m.shrunk.as_ref());
    a.unwrap_or(false)
        || b.unwrap_or(false)
        // and by the frame origins (the primitives' centres): GJK also misses coaxial
        // cylinders one inside the other
        || other.shape.contains_point(&other.pos, &Point3::from(m.pos.translation.vector))
        || m.shrunk.contains_point(&m.pos, &Point3::from(other.pos.translation.vector))
}

/// Does `m`, travelling `travel` mm along `dir` into its final pose, run into `other`
/// (penetrate it by more than [`MATE_DEPTH`]) before it gets there? The shrunk shape is
/// cast, so touching and sliding along a face are not hits.
fn blocks(m: &Placed, other: &Placed, dir: Vector3<f32>, travel: f32) -> bool {
    let start = Translation3::from(-dir * travel) * m.pos;
    let opts = ShapeCastOptions {
        max_time_of_impact: 1.0,
        target_distance: 0.0,
        stop_at_penetration: true,
        compute_impact_geometry_on_penetration: false,
    };
    let vel = dir * travel;
    let zero = Vector3::zeros();
    let hit = query::cast_shapes(
        &start,
        &vel,
        m.shrunk.as_ref(),
        &other.pos,
        &zero,
        other.shape.as_ref(),
        opts,
    )
    .ok()
    .flatten()
    // asked the other way round too (see `overlaps`)
    .or_else(|| {
        query::cast_shapes(
            &other.pos,
            &-vel,
            other.shape.as_ref(),
            &start,
            &zero,
            m.shrunk.as_ref(),
            opts,
        )
        .ok()
        .flatten()
    });
    hit.is_some_and(|h| travel * (1.0 - h.time_of_impact) > FINAL_CONTACT as f32)
}

/// One approach to check: body `moving` travels along `direction` into its final pose;
/// `passive` are the attachment's other parts.
#[derive(Debug, Clone, PartialEq)]
pub struct ApproachQuery {
    pub moving: usize,
    pub passive: Vec<usize>,
    pub direction: Vector3<f64>,
}

/// Casts every approach (the broad phase is the scene's BVH).
pub fn blocked_approaches(scene: &Scene, queries: &[ApproachQuery]) -> Vec<CastResult> {
    queries
        .iter()
        .map(|q| scene.cast(q.moving, &q.direction, &q.passive))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cuboid(w: f64, l: f64, h: f64) -> ShapeSpec {
        ShapeSpec::new(Primitive::Cuboid {
            width: w,
            length: l,
            height: h,
        })
    }

    fn at(x: f64, y: f64, z: f64) -> Pose {
        Pose::translation(x, y, z)
    }

    #[test]
    fn geometry_cast_blocks_and_mates() {
        // a slab at z 5..10, a pin coming down onto the floor slab through it
        let slab = cuboid(50.0, 50.0, 5.0).build().unwrap();
        let pin = ShapeSpec::new(Primitive::Cylinder {
            radius: 1.5,
            height: 10.0,
        })
        .build()
        .unwrap();
        let scene = Scene::new(&[
            (slab.clone(), at(0.0, 0.0, 2.5)),  // 0: floor z 0..5
            (pin, at(0.0, 0.0, 5.0)),           // 1: pin z 0..10
            (slab.clone(), at(0.0, 0.0, 12.5)), // 2: cover z 10..15
        ]);
        let down = Vector3::new(0.0, 0.0, -1.0);
        let r = scene.cast(1, &down, &[]);
        assert_eq!(r.blockers, vec![2]);
        assert_eq!(r.mates, vec![0]);
        let up = Vector3::new(0.0, 0.0, 1.0);
        let r = scene.cast(1, &up, &[]);
        assert!(r.blockers.is_empty(), "{r:?}");
        // the cover comes down onto the pin's top: touching only, not blocked
        let r = scene.cast(2, &down, &[]);
        assert!(r.blockers.is_empty(), "{r:?}");
    }

    #[test]
    fn geometry_grazing_is_not_blocking() {
        let a = cuboid(10.0, 10.0, 10.0).build().unwrap();
        // b stands right next to a (touching face x = 5): a slides down along it
        let scene = Scene::new(&[(a.clone(), at(0.0, 0.0, 5.0)), (a, at(10.0, 0.0, 5.0))]);
        let r = scene.cast(0, &Vector3::new(0.0, 0.0, -1.0), &[]);
        assert!(r.blockers.is_empty(), "{r:?}");
        let r = scene.cast(0, &Vector3::new(1.0, 0.0, 0.0), &[]);
        assert!(r.blockers.is_empty(), "{r:?}");
        let r = scene.cast(0, &Vector3::new(-1.0, 0.0, 0.0), &[]);
        assert_eq!(r.blockers, vec![1]);
    }

    #[test]
    fn geometry_bad_dimensions() {
        let s = ShapeSpec::new(Primitive::Cylinder {
            radius: -1.5,
            height: 10.0,
        });
        assert_eq!(s.validate()[0].property(), Some("radius"));
        assert!(s.build().is_err());
        let hull = ShapeSpec::new(Primitive::ConvexHull {
            points: vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(1.0, 1.0, 0.0),
            ],
        });
        assert!(!hull.validate().is_empty());
        let hull = ShapeSpec::new(Primitive::ConvexHull {
            points: vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
        });
        assert!(hull.build().is_ok());
    }

    #[test]
    fn geometry_cylinder_axis_and_feature() {
        let mut s = ShapeSpec::new(Primitive::Cylinder {
            radius: 3.0,
            height: 30.0,
        });
        s.axis = Vector3::new(1.0, 0.0, 0.0);
        let f = s.inferred_features();
        assert_eq!(f[0].diameter, 6.0);
        assert_eq!(axis_aligned(&f[0].axis), Some(0));
        let solid = s.build().unwrap();
        let aabb = solid.shape.compute_aabb(&solid.local);
        assert!((aabb.maxs.x - 15.0).abs() < 1e-4 && (aabb.maxs.y - 3.0).abs() < 1e-4);
    }
}
