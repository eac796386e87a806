//! Synthetic missions for benchmarks and property tests: `asmkb generate`.
//!
//! A generated mission stacks tiles (`stack-tile`, four tapped M3 holes) into a
//! structure of the chosen shape and fastens each tile to the one below with `F` screws
//! (`screw0`, each driven through one of the tile's holes into one of the lower tile's:
//! one attachment with three parts). A tile's holes take its own `F` screws and those of
//! the tiles on it, so a tile carries at most `(4 - F) / F` tiles (`F` at most
//! [`MAX_FASTENERS`]): a support that is full passes its tile to the next one with room
//! (in its layer, then the closest earlier tile). The ordering is expressed only through
//! blocked-by relations, as the paper does:
//!
//! - placing tile `i` on its support is blocked by every tile placed on `i` and by its
//!   own screws (so it comes first), and each screw of tile `i` is blocked by the
//!   tiles placed on `i` (a tile on top would cover the screw head);
//! - every tenth tile with at least two screws has its first two screws in one
//!   stability-dependence group.
//!
//! All blocked-by edges go from a tile to tiles placed later, so the relations are
//! acyclic by construction. The output is deterministic per seed.

use std::fmt::Write as _;

/// Tapped holes of a `stack-tile` (kb/catalog.ttl).
pub const TILE_HOLES: usize = 4;

/// The most screws per tile: its own and one tile's on it fill its holes.
pub const MAX_FASTENERS: usize = TILE_HOLES / 2;

/// The structure of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// Each tile on the previous one.
    Chain,
    /// A binary tree: tile i on tile (i-1)/2.
    Tree,
    /// Layers of about sqrt(n) tiles, each on a random tile of the layer below.
    Layered,
    /// Each tile on a random earlier tile.
    Random,
}

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GenSpec {
    /// Parts wanted (tiles + screws): the mission has the largest count of the form
    /// `tiles + (tiles - 1) * fasteners` not above it, with at least 2 tiles
    /// ([`GenSpec::counts`]).
    pub parts: usize,
    pub seed: u64,
    pub shape: Shape,
    /// Screws per tile (0 to [`MAX_FASTENERS`]).
    pub fasteners: usize,
}

use crate::rng::Rng;

/// The support of each tile (`None` for the base tile 0): the shape's choice, or, when
/// that tile carries `max_children` already, the next one with room in the same range,
/// else the closest earlier tile with room (there always is one: each tile has room for
/// at least one).
fn supports(tiles: usize, shape: Shape, max_children: usize, rng: &mut Rng) -> Vec<Option<usize>> {
    let mut out = Vec::with_capacity(tiles);
    out.push(None);
    let mut children = vec![0usize; tiles];
    let width = (tiles as f64).sqrt().ceil().max(1.0) as usize;
    for i in 1..tiles {
        // the shape's range of supports for tile i, and its preferred one
        let (lo, hi, pick) = match shape {
            Shape::Chain => (i - 1, i, i - 1),
            Shape::Tree => (0, i, (i - 1) / 2),
            Shape::Random => (0, i, rng.below(i)),
            Shape::Layered => {
                let layer = i.div_ceil(width);
                let (lo, hi) = if layer <= 1 {
                    (0, 1)
                } else {
                    (1 + (layer - 2) * width, 1 + (layer - 1) * width)
                };
                let hi = hi.min(i);
                (lo, hi, lo + rng.below(hi - lo))
            }
        };
        let n = hi - lo;
        let s = (0..n)
            .map(|k| lo + (pick - lo + k) % n)
            .chain((0..i).rev())
            .find(|&t| children[t] < max_children)
            .unwrap_or(i - 1);
        children[s] += 1;
        out.push(Some(s));
    }
    out.truncate(tiles);
    out
}

/// The size of the mission [`generate`] writes for `spec`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GenCounts {
    pub tiles: usize,
    /// Screws (`fasteners` per tile but the base tile).
    pub screws: usize,
    /// Tiles and screws.
    pub parts: usize,
    /// A placing per tile but the base, and a screwing per screw.
    pub attachments: usize,
}

impl GenSpec {
    /// What [`generate`] writes for this spec, counted without writing it.
    pub fn counts(&self) -> GenCounts {
        let tiles = (self.parts / (self.fasteners + 1)).max(2);
        let screws = (tiles - 1) * self.fasteners;
        GenCounts {
            tiles,
            screws,
            parts: tiles + screws,
            attachments: (tiles - 1) + screws,
        }
    }

    /// The mission's `name:`.
    pub fn name(&self) -> String {
        format!(
            "generated-{}-{}-{}",
            format!("{:?}", self.shape).to_lowercase(),
            self.parts,
            self.seed
        )
    }
}

/// Writes the mission as YAML.
pub fn generate(spec: &GenSpec) -> String {
    generate_with_progress(spec, &mut |_, _| {})
}

/// [`generate`], calling `progress(done, total)` now and then (every 4,096 tiles) so a
/// caller can draw a progress bar for a large mission.
pub fn generate_with_progress(spec: &GenSpec, progress: &mut dyn FnMut(u64, u64)) -> String {
    let per_tile = spec.fasteners + 1;
    let tiles = (spec.parts / per_tile).max(2);
    let mut rng = Rng::new(spec.seed);
    let max_children = match spec.fasteners {
        0 => usize::MAX,
        f => ((TILE_HOLES.saturating_sub(f)) / f).max(1),
    };
    let support = supports(tiles, spec.shape, max_children, &mut rng);
    let mut on_top: Vec<Vec<usize>> = vec![Vec::new(); tiles];
    for (i, s) in support.iter().enumerate() {
        if let Some(s) = s {
            on_top[*s].push(i);
        }
    }
    let mut y = String::with_capacity(tiles * per_tile * 64);
    let shape = format!("{:?}", spec.shape).to_lowercase();
    let _ = writeln!(
        y,
        "# generated by `asmkb generate --parts {} --seed {} --shape {shape} --fasteners {}`",
        spec.parts, spec.seed, spec.fasteners
    );
    let _ = writeln!(y, "name: {}", spec.name());
    y.push_str("parts:\n");
    let total = 3 * tiles as u64;
    let mut tick = |phase: u64, t: usize| {
        if t.is_multiple_of(4096) {
            progress(phase * tiles as u64 + t as u64, total);
        }
    };
    for t in 0..tiles {
        tick(0, t);
        let _ = writeln!(y, "  t{t}: stack-tile");
        for f in 0..spec.fasteners {
            if t > 0 {
                let _ = writeln!(y, "  s{t}_{f}: screw0");
            }
        }
    }
    y.push_str("attachments:\n");
    for (t, s) in support.iter().enumerate().skip(1) {
        tick(1, t);
        let s = s.unwrap_or(0);
        let _ = writeln!(
            y,
            "  p{t}: {{parts: [t{t}, t{s}], type: placing, approach: top}}"
        );
        for f in 0..spec.fasteners {
            let _ = writeln!(
                y,
                "  f{t}_{f}: {{parts: [s{t}_{f}, t{t}, t{s}], type: screwing, approach: top}}"
            );
        }
    }
    let mut blocked = String::new();
    for (t, tops) in on_top.iter().enumerate().skip(1) {
        tick(2, t);
        let above: Vec<String> = tops.iter().map(|c| format!("t{c}")).collect();
        // The tile is placed before its own screws go in, and before anything is on it.
        let screws: Vec<String> = (0..spec.fasteners).map(|f| format!("s{t}_{f}")).collect();
        let placing: Vec<String> = above.iter().chain(&screws).cloned().collect();
        if !placing.is_empty() {
            let _ = writeln!(blocked, "    p{t}: [{}]", placing.join(", "));
        }
        if !above.is_empty() {
            for f in 0..spec.fasteners {
                let _ = writeln!(blocked, "    f{t}_{f}: [{}]", above.join(", "));
            }
        }
    }
    let mut groups = String::new();
    if spec.fasteners >= 2 {
        for t in (1..tiles).filter(|t| t % 10 == 0) {
            let _ = writeln!(groups, "    - [f{t}_0, f{t}_1]");
        }
    }
    if !blocked.is_empty() || !groups.is_empty() {
        y.push_str("relations:\n");
        if !blocked.is_empty() {
            y.push_str("  blocked-by:\n");
            y.push_str(&blocked);
        }
        if !groups.is_empty() {
            y.push_str("  stability-dependence:\n");
            y.push_str(&groups);
        }
    }
    progress(total, total);
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::parse_mission;

    #[test]
    fn every_shape_parses_and_has_the_requested_size() {
        for shape in [Shape::Chain, Shape::Tree, Shape::Layered, Shape::Random] {
            let spec = GenSpec {
                parts: 300,
                seed: 7,
                shape,
                fasteners: 2,
            };
            let text = generate(&spec);
            let m = parse_mission("gen.yaml", &text).unwrap_or_else(|e| panic!("{shape:?}: {e:?}"));
            assert_eq!(m.parts.len(), 100 * 3 - 2, "{shape:?}");
            assert_eq!(m.attachments.len(), 99 * 3, "{shape:?}");
            assert!(!m.blocked_by.is_empty(), "{shape:?}");
            assert_eq!(m.stability_groups.len(), 9, "{shape:?}");
            let c = spec.counts();
            assert_eq!(
                (c.parts, c.attachments, c.tiles, c.screws),
                (m.parts.len(), m.attachments.len(), 100, 198),
                "{shape:?}"
            );
            assert_eq!(m.name, spec.name());
        }
    }

    #[test]
    fn same_seed_same_mission_other_seed_other_mission() {
        let spec = GenSpec {
            parts: 200,
            seed: 1,
            shape: Shape::Random,
            fasteners: 1,
        };
        assert_eq!(generate(&spec), generate(&spec));
        assert_ne!(generate(&spec), generate(&GenSpec { seed: 2, ..spec }));
    }

    #[test]
    fn blocked_by_edges_point_to_later_tiles() {
        let text = generate(&GenSpec {
            parts: 500,
            seed: 3,
            shape: Shape::Layered,
            fasteners: 0,
        });
        let m = parse_mission("gen.yaml", &text).unwrap();
        for b in &m.blocked_by {
            let a: usize = b.attachment.value[1..]
                .split('_')
                .next()
                .unwrap()
                .parse()
                .unwrap();
            let p: usize = b.part.value[1..]
                .split('_')
                .next()
                .unwrap()
                .parse()
                .unwrap();
            assert!(p >= a, "{} blocked by {}", b.attachment.value, b.part.value);
        }
    }
}
