//! The Fx hash of the rule engine's indexes, the HTN search's interned states and the
//! tree engine's tables: `rustc-hash` (rustc's own, whose 2.x finisher mixes the low
//! bits hashbrown indexes by), re-exported under the names the modules use. Fast on
//! short keys of small integers; not DoS-resistant, which symbols from the KB and the
//! mission do not need.

pub(crate) use rustc_hash::{FxHashMap, FxHashSet, FxHasher};

/// The hasher's builder, for the `HashSet`s built with a capacity.
pub(crate) type FxBuild = std::hash::BuildHasherDefault<FxHasher>;
