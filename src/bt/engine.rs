//! The tick engine, with BehaviorTree.CPP v4 semantics.
//!
//! [`Tree::build`] validates a document and flattens its main tree (SubTrees inlined, each
//! instance with its own blackboard scope) into an arena: nodes with child index ranges,
//! leaves with port bindings resolved to blackboard slots. Ticking allocates nothing
//! (unless the trace is on). Leaves call a [`World`].
//!
//! Building resolves each node's ID and each SubTree's tree through maps made once per
//! build (not scans of the document's lists), and keeps every label, leaf ID, port name
//! and literal value once in the shape's string table: a 10,000-part mission inlines its
//! skill trees into ~10^6 nodes, which would otherwise cost an allocation per label and
//! per port.
//!
//! A SubTree's tree is inlined once per instance, and the skill trees of a plan are
//! instantiated hundreds of times: the first instance of a tree is built from the
//! document and recorded as a `Template` (its nodes, leaves and bindings relative to
//! where they start, the blackboard keys its ports name in the order they are first
//! met), and every later instance copies the template, offsetting its indices and
//! resolving its keys in the instance's scope. That reads no string and hashes only the
//! keys, and builds exactly what building from the document builds (a body that reads
//! the blackboard while building, or inlines SubTrees itself, is always built from the
//! document).
//!
//! Control flow follows BT.CPP 4.x (`sequence_node.cpp`, `reactive_sequence.cpp`,
//! `sequence_with_memory_node.cpp`, `fallback_node.cpp`, `reactive_fallback.cpp`,
//! `parallel_node.cpp`, `inverter_node.cpp`, `force_*_node.cpp`, `retry_node.cpp`,
//! `repeat_node.cpp`, `subtree_node.cpp`), including halting (`haltChild`,
//! `resetChildren`). Two deliberate differences: a RetryUntilSuccessful with
//! `num_attempts="-1"` (or a Repeat with `num_cycles="-1"`) returns RUNNING after each
//! failed attempt (each cycle) instead of looping inside one tick, so that a synchronous
//! child can never hang a tick; and a leaf that returns IDLE counts as FAILURE (BT.CPP
//! throws).

use std::rc::Rc;
use std::sync::Arc;

use crate::fxhash::{FxHashMap, FxHashSet};

use super::error::BtError;
use super::manifest::{Builtin, NodeKind, NodeManifest};
use super::model::{BehaviorTreeDoc, Node, Resolved, TreeDef, blackboard_ref, is_reserved_attr};

/// BehaviorTree.CPP's `NodeStatus`. (`repr(u8)`: an idle state is a zero byte, which
/// the tree's zeroed node states rely on.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Status {
    Idle,
    Running,
    Success,
    Failure,
    Skipped,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Idle => "IDLE",
            Status::Running => "RUNNING",
            Status::Success => "SUCCESS",
            Status::Failure => "FAILURE",
            Status::Skipped => "SKIPPED",
        }
    }
    fn active(self) -> bool {
        !matches!(self, Status::Idle | Status::Skipped)
    }
}

/// Index of a node in a built [`Tree`].
pub type NodeId = u32;

#[derive(Debug, Clone, PartialEq, Eq)]
enum PortValue {
    /// Into the shape's string table.
    Literal(u32),
    Slot(u32),
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct PortBinding {
    /// Into the shape's string table.
    name: u32,
    value: PortValue,
}

/// The ports of one leaf, resolved against the blackboard.
pub struct Ports<'a> {
    bindings: &'a [PortBinding],
    values: &'a mut [Option<String>],
    strs: &'a [Box<str>],
}

impl<'a> Ports<'a> {
    /// The value of an input port: its literal, or the blackboard entry it names
    /// (`None` if the entry is unset or the node has no such port).
    pub fn get(&self, name: &str) -> Option<&str> {
        let b = self.binding(name)?;
        match &b.value {
            PortValue::Literal(s) => Some(&self.strs[*s as usize]),
            PortValue::Slot(i) => self.values[*i as usize].as_deref(),
        }
    }

    /// Writes an output port (one bound to a `{blackboard}` entry). False if the port is
    /// missing or bound to a literal.
    pub fn set(&mut self, name: &str, value: &str) -> bool {
        let Some(b) = self.binding(name) else {
            return false;
        };
        match &b.value {
            PortValue::Literal(_) => false,
            PortValue::Slot(i) => {
                let slot = &mut self.values[*i as usize];
                match slot {
                    Some(s) => {
                        s.clear();
                        s.push_str(value);
                    }
                    None => *slot = Some(value.to_string()),
                }
                true
            }
        }
    }

    fn binding(&self, name: &str) -> Option<&'a PortBinding> {
        let strs = self.strs;
        self.bindings
            .iter()
            .find(|b| &*strs[b.name as usize] == name)
    }

    /// `(port, value)` in attribute order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, Option<&str>)> + '_ {
        self.bindings.iter().map(|b| {
            (
                &*self.strs[b.name as usize],
                match &b.value {
                    PortValue::Literal(s) => Some(&*self.strs[*s as usize]),
                    PortValue::Slot(i) => self.values[*i as usize].as_deref(),
                },
            )
        })
    }

    pub fn len(&self) -> usize {
        self.bindings.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bindings.is_empty()
    }
}

/// What the leaves of a tree act on: a robot, or a simulation of one.
pub trait World {
    /// Ticks an Action: SUCCESS, FAILURE or RUNNING (ticked again on the next tick).
    fn tick_action(&mut self, id: &str, ports: &mut Ports<'_>) -> Status;
    /// Evaluates a Condition.
    fn check_condition(&mut self, id: &str, ports: &Ports<'_>) -> bool;
    /// A RUNNING action is interrupted.
    fn halt(&mut self, id: &str, ports: &Ports<'_>) {
        let _ = (id, ports);
    }
}

impl<W: World + ?Sized> World for &mut W {
    fn tick_action(&mut self, id: &str, ports: &mut Ports<'_>) -> Status {
        (**self).tick_action(id, ports)
    }
    fn check_condition(&mut self, id: &str, ports: &Ports<'_>) -> bool {
        (**self).check_condition(id, ports)
    }
    fn halt(&mut self, id: &str, ports: &Ports<'_>) {
        (**self).halt(id, ports)
    }
}

/// One entry of the tick trace: a node finished a tick with `status`, or was halted
/// (`status == Idle`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TraceEvent {
    pub tick: u32,
    pub node: NodeId,
    pub status: Status,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Op {
    Sequence,
    ReactiveSequence,
    SequenceWithMemory,
    Fallback,
    ReactiveFallback,
    Parallel { success: i32, failure: i32 },
    Inverter,
    ForceSuccess,
    ForceFailure,
    Retry(i32),
    Repeat(i32),
    SubTree,
    Action(u32),
    Condition(u32),
    AlwaysSuccess,
    AlwaysFailure,
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct Def {
    op: Op,
    kids: (u32, u32),
    parent: u32,
    /// Into the shape's string table.
    label: u32,
}

#[derive(Debug, Clone, Copy)]
struct NodeState {
    status: Status,
    /// current child / attempt / cycle / running child (+1; 0 = none)
    idx: u32,
    /// skipped count / Parallel successes
    a: u32,
    /// Parallel failures
    b: u32,
}

/// `n` nodes' states, all idle, allocated zeroed: an idle state is all zero bytes, and
/// the allocator hands a large zeroed block out untouched, so the pages of nodes never
/// ticked (the repair branches of a nominal run) are never faulted in. (`vec![s; n]`
/// writes every state: 235 MB of pages at 100,000 parts.)
fn idle_states(n: usize) -> Vec<NodeState> {
    const _: () = assert!(Status::Idle as u8 == 0);
    let Ok(layout) = std::alloc::Layout::array::<NodeState>(n) else {
        // not reached: `n` states take fewer bytes than the `n` nodes already made
        return vec![IDLE; n];
    };
    if layout.size() == 0 {
        return Vec::new();
    }
    // SAFETY: the layout is non-zero-sized. All-zero bytes are a valid `NodeState`,
    // `IDLE` (`Status` is `repr(u8)` with `Idle` its 0, checked above; the rest are
    // integers); the pointer, the length and the capacity are those of one allocation
    // of `n` states by the global allocator, which is what `Vec` frees.
    unsafe {
        let p = std::alloc::alloc_zeroed(layout);
        if p.is_null() {
            std::alloc::handle_alloc_error(layout);
        }
        Vec::from_raw_parts(p.cast::<NodeState>(), n, n)
    }
}

const IDLE: NodeState = NodeState {
    status: Status::Idle,
    idx: 0,
    a: 0,
    b: 0,
};

#[derive(Debug, Clone, PartialEq, Eq)]
struct Leaf {
    /// Into the shape's string table.
    id: u32,
    ports: (u32, u32),
}

const NONE: u32 = u32::MAX;
/// Deepest node nesting after inlining SubTrees.
pub const MAX_BUILD_DEPTH: usize = 4096;

/// A built, tickable tree.
#[derive(Debug, Clone)]
pub struct Tree {
    /// The built structure, immutable once built and shared by clones (a Monte Carlo
    /// trial clones a tree for the price of its run-time state).
    shape: Arc<Shape>,
    state: Vec<NodeState>,
    values: Vec<Option<String>>,
    trace: Option<Vec<TraceEvent>>,
    ticks: u32,
}

#[derive(Debug)]
struct Shape {
    defs: Vec<Def>,
    kids: Vec<u32>,
    leaves: Vec<Leaf>,
    bindings: Vec<PortBinding>,
    /// Labels, leaf IDs, port names and literal port values, each once.
    strs: Vec<Box<str>>,
    root_scope: FxHashMap<String, u32>,
}

struct Scope<'d> {
    /// Port or key name (borrowed from the document) -> slot.
    map: FxHashMap<&'d str, u32>,
    parent: Option<usize>,
    autoremap: bool,
}

/// A SubTree body as its tree's first instance built it, for the later instances
/// ([`Builder::replay`]). Node indices are relative to the body's root (the root's
/// `parent` is [`NONE`]), child ranges to the body's first child entry, leaf and binding
/// indices to the body's first; a [`PortValue::Slot`] is an index into `keys`.
struct Template<'d> {
    defs: Vec<Def>,
    kids: Vec<u32>,
    leaves: Vec<Leaf>,
    bindings: Vec<PortBinding>,
    /// The blackboard keys the body's ports name, in the order the build first met them
    /// (resolving them in this order makes the slots the build makes).
    keys: Vec<&'d str>,
    /// The depth of the body's deepest node below its root.
    height: usize,
}

struct Builder<'d> {
    /// The document's trees by ID (the first of an ID, as [`BehaviorTreeDoc::tree`]).
    trees: FxHashMap<&'d str, &'d TreeDef>,
    /// Its custom node manifests by ID (as [`BehaviorTreeDoc::resolve`]).
    customs: FxHashMap<&'d str, &'d NodeManifest>,
    /// The string table being built, and where each string is in it.
    strs: Vec<Box<str>>,
    interned: FxHashMap<&'d str, u32>,
    /// By string-table index: what that node ID resolves to, once asked.
    resolved: Vec<Option<Option<Resolved<'d>>>>,
    defs: Vec<Def>,
    kids: Vec<u32>,
    leaves: Vec<Leaf>,
    bindings: Vec<PortBinding>,
    values: Vec<Option<String>>,
    /// The root's scope, then those of the SubTree instances being built (a stack).
    scopes: Vec<Scope<'d>>,
    /// Children's indices being collected (a stack shared by the recursion).
    scratch: Vec<u32>,
    errs: Vec<BtError>,
    /// Whether SubTree bodies are replayed from [`Template`]s (else each instance is
    /// built from the document).
    reuse: bool,
    /// By tree ID: its template, or `None` if its body cannot be replayed.
    templates: FxHashMap<&'d str, Option<Rc<Template<'d>>>>,
    /// `(binding index, key)` of every binding to a blackboard slot, in binding order.
    slot_keys: Vec<(u32, &'d str)>,
    /// How many times the build read the blackboard or inlined a SubTree (what a
    /// [`Template`] cannot replay).
    dynamic: u32,
}

/// How big the built tree will be: nodes, leaves, ports and blackboard slots of the
/// main tree with every SubTree expanded (each tree counted once, then reused), so the builder's
/// vectors are allocated once instead of regrowing (on a 3,500-node repaired tree the
/// regrowth copies were a seventh of the build).
#[derive(Clone, Copy, Default)]
struct Size {
    nodes: usize,
    leaves: usize,
    /// Ports written on nodes other than SubTrees (the bindings, but for defaults).
    ports: usize,
    /// Blackboard slots: one per key a scope's nodes name and per literal SubTree
    /// port (fewer when a key is remapped to the parent's).
    slots: usize,
}

impl std::ops::AddAssign for Size {
    /// Saturating: trees that call each other twice per level reach 2^41 nodes in 41
    /// levels of a 4 KB document.
    fn add_assign(&mut self, o: Size) {
        self.nodes = self.nodes.saturating_add(o.nodes);
        self.leaves = self.leaves.saturating_add(o.leaves);
        self.ports = self.ports.saturating_add(o.ports);
        self.slots = self.slots.saturating_add(o.slots);
    }
}

/// How many nodes building `doc`'s main tree makes: every SubTree instance counted with
/// its whole body (saturating at `usize::MAX`), computed in time linear in the document
/// (each tree counted once). A caller refuses a document past its node limit with this
/// before building, since the build makes every instance.
pub fn expanded_node_count(doc: &BehaviorTreeDoc) -> usize {
    let mut trees = FxHashMap::default();
    for t in &doc.trees {
        trees.entry(t.id.as_str()).or_insert(t);
    }
    expanded_size(doc, &trees).nodes
}

/// The most entries the builder reserves up front (more regrow as they are made).
const MAX_RESERVE: usize = 1 << 22;

/// A SubTree reference to a tree being counted (a recursion, which the validator
/// reports) counts nothing, so the walk visits each tree once.
fn expanded_size<'d>(doc: &'d BehaviorTreeDoc, trees: &FxHashMap<&'d str, &'d TreeDef>) -> Size {
    /// The size of `n` and below; the blackboard keys its nodes name are gathered in
    /// `keys` (a key is one slot per scope, however many ports name it) and counted by
    /// the caller, per tree: a SubTree's body is a scope of its own.
    fn of<'d>(
        n: &'d Node,
        trees: &FxHashMap<&'d str, &'d TreeDef>,
        memo: &mut FxHashMap<&'d str, Size>,
        keys: &mut FxHashSet<&'d str>,
    ) -> Size {
        let subtree = n.id == "SubTree";
        let mut size = Size {
            nodes: 1,
            leaves: usize::from(n.children.is_empty()),
            ports: 0,
            slots: 0,
        };
        for (k, v) in &n.attrs {
            if is_reserved_attr(k) || (subtree && (k == "ID" || k == "_autoremap")) {
                continue;
            }
            match blackboard_ref(v) {
                Some(r) => {
                    keys.insert(if r == "=" { k } else { r });
                }
                // a SubTree's literal port is a slot of its body's scope
                None if subtree => size.slots += 1,
                None => {}
            }
            if !subtree {
                size.ports += 1;
            }
        }
        if subtree && let Some(t) = n.attr("ID").and_then(|id| trees.get(id).copied()) {
            size += match memo.get(t.id.as_str()) {
                Some(&s) => s,
                None => {
                    memo.insert(&t.id, Size::default());
                    let mut inner = FxHashSet::default();
                    let mut s = of(&t.root, trees, memo, &mut inner);
                    s.slots = s.slots.saturating_add(inner.len());
                    memo.insert(&t.id, s);
                    s
                }
            };
        }
        for k in &n.children {
            size += of(k, trees, memo, keys);
        }
        size
    }
    let mut memo = FxHashMap::default();
    let mut keys = FxHashSet::default();
    doc.tree(&doc.main_tree)
        .map(|m| {
            let mut s = of(&m.root, trees, &mut memo, &mut keys);
            s.slots = s.slots.saturating_add(keys.len());
            s
        })
        .unwrap_or_default()
}

impl<'d> Builder<'d> {
    fn new(doc: &'d BehaviorTreeDoc, reuse: bool) -> Builder<'d> {
        let mut trees = FxHashMap::default();
        for t in &doc.trees {
            trees.entry(t.id.as_str()).or_insert(t);
        }
        let mut customs = FxHashMap::default();
        for m in &doc.models {
            if m.kind != NodeKind::SubTree {
                customs.entry(m.id.as_str()).or_insert(m);
            }
        }
        let size = expanded_size(doc, &trees);
        Builder {
            trees,
            customs,
            strs: Vec::new(),
            interned: FxHashMap::default(),
            resolved: Vec::new(),
            defs: Vec::with_capacity(size.nodes.min(MAX_RESERVE)),
            kids: Vec::with_capacity(size.nodes.min(MAX_RESERVE)),
            leaves: Vec::with_capacity(size.leaves.min(MAX_RESERVE)),
            bindings: Vec::with_capacity(size.ports.min(MAX_RESERVE)),
            values: Vec::with_capacity(size.slots.min(MAX_RESERVE)),
            scopes: vec![Scope {
                map: FxHashMap::default(),
                parent: None,
                autoremap: false,
            }],
            scratch: Vec::new(),
            errs: Vec::new(),
            reuse,
            templates: FxHashMap::default(),
            slot_keys: Vec::new(),
            dynamic: 0,
        }
    }

    /// The slot of a binding to the key `key` (logged for a [`Template`]).
    fn bound_slot(&mut self, scope: usize, key: &'d str) -> PortValue {
        self.slot_keys.push((self.bindings.len() as u32, key));
        PortValue::Slot(self.slot(scope, key))
    }

    /// Builds the body of an instance of `tree` (the SubTree node `me`, whose scope is
    /// `scope`): replayed from its template, else built from the document (and, for its
    /// first instance, recorded as its template).
    fn body(&mut self, tree: &'d TreeDef, scope: usize, me: u32, depth: usize) -> u32 {
        if !self.reuse {
            return self.add(&tree.root, scope, me, depth);
        }
        match self.templates.get(tree.id.as_str()) {
            Some(Some(t)) if depth + t.height <= MAX_BUILD_DEPTH => {
                let t = t.clone();
                self.replay(&t, scope, me)
            }
            Some(_) => self.add(&tree.root, scope, me, depth),
            None => {
                let (root, t) = self.record(tree, scope, me, depth);
                self.templates.insert(&tree.id, t.map(Rc::new));
                root
            }
        }
    }

    /// Builds the body of `tree` from the document, and its [`Template`] if it can be
    /// replayed: nothing in it read the blackboard or inlined a SubTree, and no error.
    fn record(
        &mut self,
        tree: &'d TreeDef,
        scope: usize,
        me: u32,
        depth: usize,
    ) -> (u32, Option<Template<'d>>) {
        let (d0, k0, l0, b0) = (
            self.defs.len() as u32,
            self.kids.len() as u32,
            self.leaves.len() as u32,
            self.bindings.len() as u32,
        );
        let (errs, dynamic) = (self.errs.len(), self.dynamic);
        let root = self.add(&tree.root, scope, me, depth);
        if self.errs.len() != errs || self.dynamic != dynamic || root != d0 {
            return (root, None);
        }
        let mut heights = Vec::with_capacity(self.defs.len() - d0 as usize);
        let defs = self.defs[d0 as usize..]
            .iter()
            .map(|d| {
                let parent = if d.parent == me { NONE } else { d.parent - d0 };
                heights.push(if parent == NONE {
                    0
                } else {
                    heights[parent as usize] + 1
                });
                Def {
                    op: match d.op {
                        Op::Action(l) => Op::Action(l - l0),
                        Op::Condition(l) => Op::Condition(l - l0),
                        op => op,
                    },
                    kids: if d.kids.0 == d.kids.1 {
                        d.kids
                    } else {
                        (d.kids.0 - k0, d.kids.1 - k0)
                    },
                    parent,
                    label: d.label,
                }
            })
            .collect();
        let kids = self.kids[k0 as usize..].iter().map(|&k| k - d0).collect();
        let leaves = self.leaves[l0 as usize..]
            .iter()
            .map(|l| Leaf {
                id: l.id,
                ports: (l.ports.0 - b0, l.ports.1 - b0),
            })
            .collect();
        let logged = &self.slot_keys[self.slot_keys.partition_point(|&(b, _)| b < b0)..];
        let mut keys: Vec<&'d str> = Vec::new();
        let mut logged = logged.iter();
        let bindings = self.bindings[b0 as usize..]
            .iter()
            .map(|b| PortBinding {
                name: b.name,
                value: match b.value {
                    PortValue::Literal(x) => PortValue::Literal(x),
                    PortValue::Slot(_) => {
                        let &(_, key) = logged.next().expect("every slot binding is logged");
                        let j = match keys.iter().position(|&k| k == key) {
                            Some(j) => j,
                            None => {
                                keys.push(key);
                                keys.len() - 1
                            }
                        };
                        PortValue::Slot(j as u32)
                    }
                },
            })
            .collect();
        let height = heights.into_iter().max().unwrap_or(0);
        let t = Template {
            defs,
            kids,
            leaves,
            bindings,
            keys,
            height,
        };
        (root, Some(t))
    }

    /// Appends a body built from `t` under the SubTree node `me` (its scope `scope`);
    /// returns its root's index.
    fn replay(&mut self, t: &Template<'d>, scope: usize, me: u32) -> u32 {
        let (d0, k0, l0, b0) = (
            self.defs.len() as u32,
            self.kids.len() as u32,
            self.leaves.len() as u32,
            self.bindings.len() as u32,
        );
        let mark = self.scratch.len();
        for &k in &t.keys {
            let s = self.slot(scope, k);
            self.scratch.push(s);
        }
        self.defs.extend(t.defs.iter().map(|d| Def {
            op: match d.op {
                Op::Action(l) => Op::Action(l + l0),
                Op::Condition(l) => Op::Condition(l + l0),
                op => op,
            },
            kids: if d.kids.0 == d.kids.1 {
                d.kids
            } else {
                (d.kids.0 + k0, d.kids.1 + k0)
            },
            parent: if d.parent == NONE { me } else { d.parent + d0 },
            label: d.label,
        }));
        self.kids.extend(t.kids.iter().map(|&k| k + d0));
        self.leaves.extend(t.leaves.iter().map(|l| Leaf {
            id: l.id,
            ports: (l.ports.0 + b0, l.ports.1 + b0),
        }));
        let slots = &self.scratch[mark..];
        for b in &t.bindings {
            let value = match b.value {
                PortValue::Literal(x) => PortValue::Literal(x),
                PortValue::Slot(j) => PortValue::Slot(slots[j as usize]),
            };
            self.bindings.push(PortBinding {
                name: b.name,
                value,
            });
        }
        self.scratch.truncate(mark);
        d0
    }

    /// `s` in the string table.
    fn intern(&mut self, s: &'d str) -> u32 {
        *self.interned.entry(s).or_insert_with(|| {
            self.strs.push(s.into());
            (self.strs.len() - 1) as u32
        })
    }

    /// What `id` resolves to: [`BehaviorTreeDoc::resolve`] through the map, once per ID.
    fn resolve(&mut self, id: &'d str) -> Option<Resolved<'d>> {
        let x = self.intern(id) as usize;
        if self.resolved.len() <= x {
            self.resolved.resize(self.strs.len(), None);
        }
        if let Some(r) = self.resolved[x] {
            return r;
        }
        let r = match Builtin::from_id(id) {
            Some(b) => Some(Resolved::Builtin(b)),
            None => self.customs.get(id).map(|&m| Resolved::Custom(m)),
        };
        self.resolved[x] = Some(r);
        r
    }

    fn slot(&mut self, scope: usize, key: &'d str) -> u32 {
        if let Some(&s) = self.scopes[scope].map.get(key) {
            return s;
        }
        let s = match (self.scopes[scope].autoremap, self.scopes[scope].parent) {
            (true, Some(p)) => self.slot(p, key),
            _ => {
                self.values.push(None);
                (self.values.len() - 1) as u32
            }
        };
        self.scopes[scope].map.insert(key, s);
        s
    }

    fn int_port(
        &mut self,
        n: &'d Node,
        scope: usize,
        port: &'static str,
        default: Option<i32>,
    ) -> i32 {
        let Some(v) = n.attr(port) else {
            return default.unwrap_or(0);
        };
        let text = match blackboard_ref(v) {
            Some(k) => {
                self.dynamic += 1;
                let key = if k == "=" { port } else { k };
                let s = self.slot(scope, key);
                self.values[s as usize].clone()
            }
            None => Some(v.to_string()),
        };
        match text.as_deref().map(str::trim).map(str::parse::<i32>) {
            Some(Ok(x)) if x >= -1 => x,
            _ => {
                self.errs.push(BtError::BadPortValue {
                    node: n.id.to_string(),
                    port: port.into(),
                    message: format!("`{v}` is not an integer >= -1 known when the tree is built"),
                    at: n.at,
                });
                0
            }
        }
    }

    /// Appends `n` (and its subtree) to the arena; returns its index.
    fn add(&mut self, n: &'d Node, scope: usize, parent: u32, depth: usize) -> u32 {
        let me = self.defs.len() as u32;
        if depth > MAX_BUILD_DEPTH {
            self.errs.push(BtError::TooDeep {
                limit: MAX_BUILD_DEPTH,
                at: n.at,
            });
            return me;
        }
        let label = n
            .name()
            .or(if n.id == "SubTree" {
                n.attr("ID")
            } else {
                None
            })
            .unwrap_or(&n.id);
        let label = self.intern(label);
        self.defs.push(Def {
            op: Op::AlwaysFailure,
            kids: (0, 0),
            parent,
            label,
        });
        let op = match self.resolve(&n.id) {
            Some(Resolved::Builtin(b)) => match b {
                Builtin::Sequence => Op::Sequence,
                Builtin::ReactiveSequence => Op::ReactiveSequence,
                Builtin::SequenceWithMemory => Op::SequenceWithMemory,
                Builtin::Fallback => Op::Fallback,
                Builtin::ReactiveFallback => Op::ReactiveFallback,
                Builtin::Parallel => {
                    let success = self.int_port(n, scope, "success_count", Some(-1));
                    let failure = self.int_port(n, scope, "failure_count", Some(1));
                    let c = n.children.len() as i32;
                    let eff = |t: i32| if t < 0 { (c + t + 1).max(0) } else { t };
                    if eff(success) > c || eff(failure) > c {
                        self.errs.push(BtError::BadPortValue {
                            node: n.id.to_string(),
                            port: "success_count".into(),
                            message: format!(
                                "thresholds ({success}, {failure}) exceed the {c} children"
                            ),
                            at: n.at,
                        });
                    }
                    Op::Parallel { success, failure }
                }
                Builtin::Inverter => Op::Inverter,
                Builtin::ForceSuccess => Op::ForceSuccess,
                Builtin::ForceFailure => Op::ForceFailure,
                Builtin::RetryUntilSuccessful => {
                    Op::Retry(self.int_port(n, scope, "num_attempts", None))
                }
                Builtin::Repeat => Op::Repeat(self.int_port(n, scope, "num_cycles", None)),
                Builtin::AlwaysSuccess => Op::AlwaysSuccess,
                Builtin::AlwaysFailure => Op::AlwaysFailure,
                Builtin::SubTree => {
                    self.dynamic += 1;
                    let Some(tree) = n.attr("ID").and_then(|id| self.trees.get(id).copied()) else {
                        return me; // reported by the validator
                    };
                    let autoremap = n.attr("_autoremap") == Some("true");
                    let mut map =
                        FxHashMap::with_capacity_and_hasher(n.attrs.len(), Default::default());
                    for (k, v) in &n.attrs {
                        if k == "ID" || k == "_autoremap" || is_reserved_attr(k) {
                            continue;
                        }
                        let s = match blackboard_ref(v) {
                            Some(r) => self.slot(scope, if r == "=" { k } else { r }),
                            None => {
                                self.values.push(Some(v.to_string()));
                                (self.values.len() - 1) as u32
                            }
                        };
                        map.insert(k.as_str(), s);
                    }
                    self.scopes.push(Scope {
                        map,
                        parent: Some(scope),
                        autoremap,
                    });
                    let inner = self.scopes.len() - 1;
                    let c = self.body(tree, inner, me, depth + 1);
                    // the body's slots are resolved: its scope is not asked again, so
                    // the scopes are a stack of the SubTrees being built (its map's
                    // memory goes to the next instance's)
                    debug_assert_eq!(self.scopes.len(), inner + 1);
                    self.scopes.truncate(inner);
                    let at = self.kids.len() as u32;
                    self.kids.push(c);
                    self.defs[me as usize].kids = (at, at + 1);
                    self.defs[me as usize].op = Op::SubTree;
                    return me;
                }
            },
            Some(Resolved::Custom(m)) => {
                let start = self.bindings.len() as u32;
                for (k, v) in &n.attrs {
                    if is_reserved_attr(k) {
                        continue;
                    }
                    let value = match blackboard_ref(v) {
                        Some(r) => self.bound_slot(scope, if r == "=" { k } else { r }),
                        None => PortValue::Literal(self.intern(v)),
                    };
                    let name = self.intern(k);
                    self.bindings.push(PortBinding { name, value });
                }
                // ports with defaults that the node omits
                for p in &m.ports {
                    if n.attr(&p.name).is_none()
                        && let Some(d) = &p.default
                    {
                        let value = match blackboard_ref(d) {
                            Some(r) => self.bound_slot(scope, if r == "=" { &p.name } else { r }),
                            None => PortValue::Literal(self.intern(d)),
                        };
                        let name = self.intern(&p.name);
                        self.bindings.push(PortBinding { name, value });
                    }
                }
                let end = self.bindings.len() as u32;
                let id = self.intern(&n.id);
                self.leaves.push(Leaf {
                    id,
                    ports: (start, end),
                });
                let l = (self.leaves.len() - 1) as u32;
                match m.kind {
                    NodeKind::Condition => Op::Condition(l),
                    _ => Op::Action(l),
                }
            }
            None => return me, // reported by the validator
        };
        self.defs[me as usize].op = op;
        if !n.children.is_empty() {
            let mark = self.scratch.len();
            for c in &n.children {
                let x = self.add(c, scope, me, depth + 1);
                self.scratch.push(x);
            }
            let at = self.kids.len() as u32;
            self.kids.extend(self.scratch.drain(mark..));
            self.defs[me as usize].kids = (at, self.kids.len() as u32);
        }
        me
    }
}

impl Tree {
    /// Validates `doc` and builds its main tree.
    pub fn build(doc: &BehaviorTreeDoc) -> Result<Tree, Vec<BtError>> {
        let errs = doc.validate();
        if !errs.is_empty() {
            return Err(errs);
        }
        Tree::build_validated(doc)
    }

    /// Builds a document already known to be valid (skips [`BehaviorTreeDoc::validate`]).
    pub fn build_validated(doc: &BehaviorTreeDoc) -> Result<Tree, Vec<BtError>> {
        Tree::build_with(doc, true)
    }

    /// [`Tree::build_validated`], replaying SubTree bodies from templates or not (the
    /// tests compare the two).
    fn build_with(doc: &BehaviorTreeDoc, reuse: bool) -> Result<Tree, Vec<BtError>> {
        let Some(main) = doc.tree(&doc.main_tree) else {
            return Err(vec![BtError::UnknownTree {
                id: doc.main_tree.clone(),
                at: None,
            }]);
        };
        let mut b = Builder::new(doc, reuse);
        b.add(&main.root, 0, NONE, 0);
        if !b.errs.is_empty() {
            return Err(b.errs);
        }
        let n = b.defs.len();
        Ok(Tree {
            shape: Arc::new(Shape {
                defs: b.defs,
                kids: b.kids,
                leaves: b.leaves,
                bindings: b.bindings,
                strs: b.strs,
                root_scope: b.scopes[0]
                    .map
                    .iter()
                    .map(|(k, &v)| (k.to_string(), v))
                    .collect(),
            }),
            state: idle_states(n),
            values: b.values,
            trace: None,
            ticks: 0,
        })
    }

    pub fn node_count(&self) -> usize {
        self.shape.defs.len()
    }

    pub fn leaf_count(&self) -> usize {
        self.shape.leaves.len()
    }

    pub fn root(&self) -> NodeId {
        0
    }

    pub fn status(&self, n: NodeId) -> Status {
        self.state[n as usize].status
    }

    /// The node's `name`, its SubTree ID, or its registration ID.
    pub fn label(&self, n: NodeId) -> &str {
        &self.shape.strs[self.shape.defs[n as usize].label as usize]
    }

    /// The registration ID of a leaf (`DetectObject`), `None` for other nodes.
    pub fn leaf_id(&self, n: NodeId) -> Option<&str> {
        match self.shape.defs[n as usize].op {
            Op::Action(l) | Op::Condition(l) => {
                Some(&self.shape.strs[self.shape.leaves[l as usize].id as usize])
            }
            _ => None,
        }
    }

    /// Whether the node is a Condition leaf (for the monitoring rule: a failed action
    /// suggests a skill contingency, a failed condition a task contingency).
    pub fn is_condition(&self, n: NodeId) -> bool {
        matches!(self.shape.defs[n as usize].op, Op::Condition(_))
    }

    /// The resolved ports of a leaf, as owned pairs (for tools and reports).
    pub fn leaf_ports(&self, n: NodeId) -> Vec<(String, Option<String>)> {
        match self.shape.defs[n as usize].op {
            Op::Action(l) | Op::Condition(l) => {
                let (s, e) = self.shape.leaves[l as usize].ports;
                self.shape.bindings[s as usize..e as usize]
                    .iter()
                    .map(|b| {
                        (
                            self.shape.strs[b.name as usize].to_string(),
                            match &b.value {
                                PortValue::Literal(v) => {
                                    Some(self.shape.strs[*v as usize].to_string())
                                }
                                PortValue::Slot(i) => self.values[*i as usize].clone(),
                            },
                        )
                    })
                    .collect()
            }
            _ => Vec::new(),
        }
    }

    pub fn children(&self, n: NodeId) -> &[u32] {
        let (s, e) = self.shape.defs[n as usize].kids;
        &self.shape.kids[s as usize..e as usize]
    }

    pub fn parent(&self, n: NodeId) -> Option<NodeId> {
        let p = self.shape.defs[n as usize].parent;
        (p != NONE).then_some(p)
    }

    /// `Sequence/Fallback#2/PickUp/Grasp`: labels from the root, `#k` (child position)
    /// where siblings share a label.
    pub fn path(&self, n: NodeId) -> String {
        let mut segs = Vec::new();
        let mut cur = n;
        loop {
            let d = &self.shape.defs[cur as usize];
            let label = &self.shape.strs[d.label as usize];
            match self.parent(cur) {
                None => {
                    segs.push(label.to_string());
                    break;
                }
                Some(p) => {
                    let sib = self.children(p);
                    let same = sib
                        .iter()
                        .filter(|&&s| self.shape.defs[s as usize].label == d.label)
                        .count();
                    if same > 1 {
                        let k = sib.iter().position(|&s| s == cur).unwrap_or(0);
                        segs.push(format!("{label}#{k}"));
                    } else {
                        segs.push(label.to_string());
                    }
                    cur = p;
                }
            }
        }
        segs.reverse();
        segs.join("/")
    }

    /// Turns the trace on (and clears it) or off.
    pub fn set_trace(&mut self, on: bool) {
        self.trace = on.then(Vec::new);
    }

    pub fn trace(&self) -> &[TraceEvent] {
        self.trace.as_deref().unwrap_or(&[])
    }

    pub fn take_trace(&mut self) -> Vec<TraceEvent> {
        self.trace.as_mut().map(std::mem::take).unwrap_or_default()
    }

    /// Ticks so far.
    pub fn ticks(&self) -> u32 {
        self.ticks
    }

    /// A root-scope blackboard entry.
    pub fn entry(&self, key: &str) -> Option<&str> {
        let s = *self.shape.root_scope.get(key)?;
        self.values[s as usize].as_deref()
    }

    /// Sets a root-scope blackboard entry (only entries the tree refers to exist).
    pub fn set_entry(&mut self, key: &str, value: &str) -> bool {
        match self.shape.root_scope.get(key) {
            Some(&s) => {
                self.values[s as usize] = Some(value.to_string());
                true
            }
            None => false,
        }
    }

    /// One tick of the root.
    pub fn tick_once<W: World + ?Sized>(&mut self, world: &mut W) -> Status {
        self.ticks = self.ticks.wrapping_add(1);
        let mut ex = Exec {
            defs: &self.shape.defs,
            kids: &self.shape.kids,
            leaves: &self.shape.leaves,
            bindings: &self.shape.bindings,
            strs: &self.shape.strs,
            st: &mut self.state,
            values: &mut self.values,
            world,
            trace: &mut self.trace,
            tick: self.ticks,
        };
        let s = ex.tick(0);
        if s != Status::Running {
            // BT.CPP: a finished root is reset before the next tick
            ex.halt_child(0);
        }
        s
    }

    /// Ticks until the root is not RUNNING, at most `max_ticks` times.
    pub fn tick_while_running<W: World + ?Sized>(
        &mut self,
        world: &mut W,
        max_ticks: usize,
    ) -> Status {
        let mut s = Status::Running;
        for _ in 0..max_ticks {
            s = self.tick_once(world);
            if s != Status::Running {
                break;
            }
        }
        s
    }

    /// Halts every RUNNING node.
    pub fn halt<W: World + ?Sized>(&mut self, world: &mut W) {
        let mut ex = Exec {
            defs: &self.shape.defs,
            kids: &self.shape.kids,
            leaves: &self.shape.leaves,
            bindings: &self.shape.bindings,
            strs: &self.shape.strs,
            st: &mut self.state,
            values: &mut self.values,
            world,
            trace: &mut self.trace,
            tick: self.ticks,
        };
        ex.halt_child(0);
    }
}

struct Exec<'t, W: World + ?Sized> {
    defs: &'t [Def],
    kids: &'t [u32],
    leaves: &'t [Leaf],
    bindings: &'t [PortBinding],
    strs: &'t [Box<str>],
    st: &'t mut [NodeState],
    values: &'t mut [Option<String>],
    world: &'t mut W,
    trace: &'t mut Option<Vec<TraceEvent>>,
    tick: u32,
}

impl<W: World + ?Sized> Exec<'_, W> {
    #[inline]
    fn kids_of(&self, i: u32) -> (u32, u32) {
        self.defs[i as usize].kids
    }

    #[inline]
    fn child(&self, i: u32, k: u32) -> u32 {
        self.kids[(self.defs[i as usize].kids.0 + k) as usize]
    }

    fn tick(&mut self, i: u32) -> Status {
        let s = self.tick_inner(i);
        self.st[i as usize].status = s;
        if let Some(t) = self.trace.as_mut() {
            t.push(TraceEvent {
                tick: self.tick,
                node: i,
                status: s,
            });
        }
        s
    }

    fn halt_child(&mut self, c: u32) {
        if self.st[c as usize].status == Status::Running {
            self.halt_node(c);
            if let Some(t) = self.trace.as_mut() {
                t.push(TraceEvent {
                    tick: self.tick,
                    node: c,
                    status: Status::Idle,
                });
            }
        }
        self.st[c as usize].status = Status::Idle;
    }

    fn reset_children(&mut self, i: u32) {
        let (s, e) = self.kids_of(i);
        for k in s..e {
            let c = self.kids[k as usize];
            self.halt_child(c);
        }
    }

    fn halt_node(&mut self, i: u32) {
        match self.defs[i as usize].op {
            Op::Action(l) => {
                let leaf = &self.leaves[l as usize];
                let (s, e) = leaf.ports;
                let ports = Ports {
                    bindings: &self.bindings[s as usize..e as usize],
                    values: self.values,
                    strs: self.strs,
                };
                self.world.halt(&self.strs[leaf.id as usize], &ports);
            }
            Op::Condition(_) | Op::AlwaysSuccess | Op::AlwaysFailure => {}
            Op::SequenceWithMemory => {
                // BT.CPP keeps current_child_idx_ on halt
                self.reset_children(i);
            }
            _ => {
                self.reset_children(i);
                let st = &mut self.st[i as usize];
                st.idx = 0;
                st.a = 0;
                st.b = 0;
            }
        }
    }

    fn tick_inner(&mut self, i: u32) -> Status {
        match self.defs[i as usize].op {
            Op::Action(l) => {
                let leaf = &self.leaves[l as usize];
                let (s, e) = leaf.ports;
                let mut ports = Ports {
                    bindings: &self.bindings[s as usize..e as usize],
                    values: self.values,
                    strs: self.strs,
                };
                match self
                    .world
                    .tick_action(&self.strs[leaf.id as usize], &mut ports)
                {
                    Status::Idle => Status::Failure,
                    s => s,
                }
            }
            Op::Condition(l) => {
                let leaf = &self.leaves[l as usize];
                let (s, e) = leaf.ports;
                let ports = Ports {
                    bindings: &self.bindings[s as usize..e as usize],
                    values: self.values,
                    strs: self.strs,
                };
                if self
                    .world
                    .check_condition(&self.strs[leaf.id as usize], &ports)
                {
                    Status::Success
                } else {
                    Status::Failure
                }
            }
            Op::AlwaysSuccess => Status::Success,
            Op::AlwaysFailure => Status::Failure,
            Op::Sequence => self.sequence(i, false),
            Op::SequenceWithMemory => self.sequence(i, true),
            Op::Fallback => self.fallback(i),
            Op::ReactiveSequence => self.reactive(i, true),
            Op::ReactiveFallback => self.reactive(i, false),
            Op::Parallel { success, failure } => self.parallel(i, success, failure),
            Op::Inverter => {
                self.st[i as usize].status = Status::Running;
                let c = self.child(i, 0);
                match self.tick(c) {
                    Status::Success => {
                        self.halt_child(c);
                        Status::Failure
                    }
                    Status::Failure => {
                        self.halt_child(c);
                        Status::Success
                    }
                    s => s,
                }
            }
            Op::ForceSuccess | Op::ForceFailure => {
                self.st[i as usize].status = Status::Running;
                let c = self.child(i, 0);
                match self.tick(c) {
                    Status::Success | Status::Failure => {
                        self.halt_child(c);
                        if matches!(self.defs[i as usize].op, Op::ForceSuccess) {
                            Status::Success
                        } else {
                            Status::Failure
                        }
                    }
                    s => s,
                }
            }
            Op::Retry(max) => {
                let c = self.child(i, 0);
                let mut do_loop = max == -1 || (self.st[i as usize].idx as i64) < max as i64;
                self.st[i as usize].status = Status::Running;
                while do_loop {
                    match self.tick(c) {
                        Status::Success => {
                            self.st[i as usize].idx = 0;
                            self.halt_child(c);
                            return Status::Success;
                        }
                        Status::Failure => {
                            let st = &mut self.st[i as usize];
                            st.idx += 1;
                            do_loop = max == -1 || (st.idx as i64) < max as i64;
                            self.halt_child(c);
                            if max == -1 {
                                return Status::Running;
                            }
                        }
                        Status::Running => return Status::Running,
                        Status::Skipped | Status::Idle => {
                            self.halt_child(c);
                            return Status::Skipped;
                        }
                    }
                }
                self.st[i as usize].idx = 0;
                Status::Failure
            }
            Op::Repeat(max) => {
                let c = self.child(i, 0);
                let mut do_loop = max == -1 || (self.st[i as usize].idx as i64) < max as i64;
                self.st[i as usize].status = Status::Running;
                while do_loop {
                    match self.tick(c) {
                        Status::Success => {
                            let st = &mut self.st[i as usize];
                            st.idx += 1;
                            do_loop = max == -1 || (st.idx as i64) < max as i64;
                            self.halt_child(c);
                            if max == -1 {
                                return Status::Running;
                            }
                        }
                        Status::Failure => {
                            self.st[i as usize].idx = 0;
                            self.halt_child(c);
                            return Status::Failure;
                        }
                        Status::Running => return Status::Running,
                        Status::Skipped | Status::Idle => {
                            self.halt_child(c);
                            return Status::Skipped;
                        }
                    }
                }
                self.st[i as usize].idx = 0;
                Status::Success
            }
            Op::SubTree => {
                self.st[i as usize].status = Status::Running;
                let (s, e) = self.kids_of(i);
                if s == e {
                    return Status::Failure;
                }
                let c = self.kids[s as usize];
                self.tick(c)
            }
        }
    }

    fn sequence(&mut self, i: u32, memory: bool) -> Status {
        let (s, e) = self.kids_of(i);
        let n = e - s;
        if !self.st[i as usize].status.active() {
            self.st[i as usize].a = 0;
        }
        self.st[i as usize].status = Status::Running;
        while self.st[i as usize].idx < n {
            let k = self.st[i as usize].idx;
            let c = self.kids[(s + k) as usize];
            match self.tick(c) {
                Status::Running => return Status::Running,
                Status::Failure | Status::Idle => {
                    if memory {
                        // do not reset current_child_idx_ on failure
                        for j in k..n {
                            let c = self.kids[(s + j) as usize];
                            self.halt_child(c);
                        }
                    } else {
                        self.reset_children(i);
                        self.st[i as usize].idx = 0;
                    }
                    return Status::Failure;
                }
                Status::Success => self.st[i as usize].idx += 1,
                Status::Skipped => {
                    let st = &mut self.st[i as usize];
                    st.idx += 1;
                    st.a += 1;
                }
            }
        }
        let all_skipped = self.st[i as usize].a == n;
        self.reset_children(i);
        let st = &mut self.st[i as usize];
        st.idx = 0;
        st.a = 0;
        if all_skipped {
            Status::Skipped
        } else {
            Status::Success
        }
    }

    fn fallback(&mut self, i: u32) -> Status {
        let (s, e) = self.kids_of(i);
        let n = e - s;
        if !self.st[i as usize].status.active() {
            self.st[i as usize].a = 0;
        }
        self.st[i as usize].status = Status::Running;
        while self.st[i as usize].idx < n {
            let k = self.st[i as usize].idx;
            let c = self.kids[(s + k) as usize];
            match self.tick(c) {
                Status::Running => return Status::Running,
                Status::Success => {
                    self.reset_children(i);
                    self.st[i as usize].idx = 0;
                    return Status::Success;
                }
                Status::Failure | Status::Idle => self.st[i as usize].idx += 1,
                Status::Skipped => {
                    let st = &mut self.st[i as usize];
                    st.idx += 1;
                    st.a += 1;
                }
            }
        }
        let all_skipped = self.st[i as usize].a == n;
        self.reset_children(i);
        let st = &mut self.st[i as usize];
        st.idx = 0;
        st.a = 0;
        if all_skipped {
            Status::Skipped
        } else {
            Status::Failure
        }
    }

    /// ReactiveSequence (`and == true`) and ReactiveFallback: every tick starts from the
    /// first child; a RUNNING child halts all the others.
    fn reactive(&mut self, i: u32, and: bool) -> Status {
        let (s, e) = self.kids_of(i);
        let n = e - s;
        let mut all_skipped = true;
        self.st[i as usize].status = Status::Running;
        for k in 0..n {
            let c = self.kids[(s + k) as usize];
            let cs = self.tick(c);
            all_skipped &= cs == Status::Skipped;
            match cs {
                Status::Running => {
                    for j in 0..n {
                        if j != k {
                            let o = self.kids[(s + j) as usize];
                            self.halt_child(o);
                        }
                    }
                    self.st[i as usize].idx = k + 1;
                    return Status::Running;
                }
                Status::Failure | Status::Idle if and => {
                    self.reset_children(i);
                    return Status::Failure;
                }
                Status::Success if !and => {
                    self.reset_children(i);
                    return Status::Success;
                }
                Status::Skipped => self.halt_child(c),
                _ => {}
            }
        }
        self.reset_children(i);
        self.st[i as usize].idx = 0;
        match (all_skipped, and) {
            (true, _) => Status::Skipped,
            (false, true) => Status::Success,
            (false, false) => Status::Failure,
        }
    }

    fn parallel(&mut self, i: u32, success: i32, failure: i32) -> Status {
        let (s, e) = self.kids_of(i);
        let n = (e - s) as i64;
        let eff = |t: i32| -> i64 {
            if t < 0 {
                (n + t as i64 + 1).max(0)
            } else {
                t as i64
            }
        };
        let (need_s, need_f) = (eff(success), eff(failure));
        self.st[i as usize].status = Status::Running;
        let mut skipped = 0i64;
        for k in 0..n as u32 {
            let c = self.kids[(s + k) as usize];
            let cst = self.st[c as usize].status;
            if !matches!(cst, Status::Success | Status::Failure) {
                match self.tick(c) {
                    Status::Skipped => skipped += 1,
                    Status::Success => self.st[i as usize].a += 1,
                    Status::Failure | Status::Idle => self.st[i as usize].b += 1,
                    Status::Running => {}
                }
            }
            let (sc, fc) = (self.st[i as usize].a as i64, self.st[i as usize].b as i64);
            if sc >= need_s || (success < 0 && sc + skipped >= need_s) {
                self.reset_children(i);
                let st = &mut self.st[i as usize];
                st.a = 0;
                st.b = 0;
                return Status::Success;
            }
            if n - fc < need_s || fc == need_f {
                self.reset_children(i);
                let st = &mut self.st[i as usize];
                st.a = 0;
                st.b = 0;
                return Status::Failure;
            }
        }
        if skipped == n {
            Status::Skipped
        } else {
            Status::Running
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bt::manifest::PortManifest;

    /// The zeroed states read as idle ones, at sizes below and above the allocator's
    /// large-block threshold, and none at all, even where the allocator hands back a
    /// block just freed with every byte set (which states not zeroed would show).
    #[test]
    fn zeroed_node_states_are_idle() {
        for n in [0, 1, 7, 300_000] {
            drop(std::hint::black_box(vec![
                0xffu8;
                n * size_of::<NodeState>()
            ]));
            let v = idle_states(n);
            assert_eq!(v.len(), n);
            assert!(
                v.iter()
                    .all(|s| (s.status, s.idx, s.a, s.b) == (Status::Idle, 0, 0, 0))
            );
        }
    }

    /// A tree definition without a position.
    fn tree(id: &str, root: Node) -> TreeDef {
        TreeDef {
            id: id.to_string(),
            root,
            at: None,
        }
    }

    #[test]
    fn the_builder_is_sized_for_the_tree_with_its_subtrees_expanded() {
        let port = |v: &str| [("key".to_string(), v.to_string())];
        let leaf = |id: &str, v: &str| Node::leaf(id, port(v));
        let sub = |id: &str, attrs: &[(&str, &str)]| {
            let mut a = vec![("ID".to_string(), id.to_string())];
            a.extend(attrs.iter().map(|(k, v)| (k.to_string(), v.to_string())));
            Node::leaf("SubTree", a)
        };
        let model = |id: &str| {
            NodeManifest::new(
                id,
                NodeKind::Action,
                vec![PortManifest::input("key", "std::string", "")],
            )
        };
        let doc = BehaviorTreeDoc {
            main_tree: "Main".into(),
            trees: vec![
                tree(
                    "Main",
                    Node::sequence(vec![
                        sub("Pick", &[("part", "{x}"), ("arm", "left")]),
                        leaf("A", "{x}"),
                        leaf("A", "lit"),
                        sub("Pick", &[("part", "{=}")]),
                    ]),
                ),
                tree(
                    "Pick",
                    Node::sequence(vec![
                        leaf("B", "{part}"),
                        leaf("C", "{y}"),
                        leaf("C", "{y}"),
                    ]),
                ),
            ],
            models: vec![model("A"), model("B"), model("C")],
        };
        let mut trees = FxHashMap::default();
        for t in &doc.trees {
            trees.insert(t.id.as_str(), t);
        }
        let size = expanded_size(&doc, &trees);
        let built = Tree::build_validated(&doc).expect("builds");
        assert_eq!(size.nodes, built.node_count());
        assert!(size.leaves >= built.leaf_count());
        // Main's Sequence, two A, two SubTree nodes and two copies of Pick (4 nodes
        // each); childless nodes are counted as leaves, SubTree nodes included
        assert_eq!((size.nodes, size.leaves), (13, 10));
        // a port on every A, B and C node
        assert_eq!(size.ports, 2 + 2 * 3);
        assert_eq!(size.ports, built.shape.bindings.len());
        // Main's scope: `x` and `part` (named by `{=}`); each Pick: `part`, `y`, and
        // the first's literal `arm`
        assert_eq!(size.slots, 2 + 2 * 2 + 1);
        assert!(size.slots >= built.values.len(), "{}", built.values.len());
        // a recursion (references to the tree being counted) expands it once: Main's 3
        // nodes, each SubTree node with one copy of Main inside (whose own references
        // count nothing)
        let doc = BehaviorTreeDoc {
            trees: vec![tree(
                "Main",
                Node::sequence(vec![sub("Main", &[]), sub("Main", &[])]),
            )],
            ..doc
        };
        let mut trees = FxHashMap::default();
        trees.insert("Main", &doc.trees[0]);
        assert_eq!(expanded_size(&doc, &trees).nodes, 1 + 2 * (1 + 3));
    }

    /// A document with IDs that resolve in every way: built-ins, a custom node listed
    /// twice (the first wins), a SubTree interface sharing a custom node's ID (ignored
    /// by resolution), two trees of one ID (the first wins), and an unknown ID.
    fn doc() -> BehaviorTreeDoc {
        let leaf = |id: &str| Node::leaf(id, [("key".to_string(), "v".to_string())]);
        BehaviorTreeDoc {
            main_tree: "Main".into(),
            trees: vec![
                tree("Main", Node::sequence(vec![leaf("A"), leaf("C")])),
                tree("Main", Node::sequence(vec![leaf("B")])),
                tree("Sub", leaf("A")),
            ],
            models: vec![
                NodeManifest::new(
                    "A",
                    NodeKind::Action,
                    vec![PortManifest::input("key", "std::string", "")],
                ),
                NodeManifest::new("A", NodeKind::Condition, vec![]),
                NodeManifest::new("Sub", NodeKind::SubTree, vec![]),
                NodeManifest::new("C", NodeKind::Condition, vec![]),
                NodeManifest::new("Sub", NodeKind::Action, vec![]),
            ],
        }
    }

    fn describe(r: Option<Resolved<'_>>) -> String {
        match r {
            None => "none".into(),
            Some(Resolved::Builtin(b)) => format!("builtin {}", b.id()),
            Some(Resolved::Custom(m)) => format!("custom {} {:?} {:?}", m.id, m.kind, m.ports),
        }
    }

    /// The builder's maps answer what the document's scans answer.
    #[test]
    fn builder_maps_agree_with_the_document_lookups() {
        let d = doc();
        let mut b = Builder::new(&d, true);
        let ids = [
            "A", "C", "Sub", "Sequence", "Fallback", "SubTree", "Nope", "Main",
        ];
        for _ in 0..2 {
            // twice: the second answers come from the memo
            for id in ids {
                assert_eq!(describe(b.resolve(id)), describe(d.resolve(id)), "{id}");
            }
        }
        for id in ["Main", "Sub", "Nope"] {
            assert_eq!(
                b.trees.get(id).map(|t| &t.root),
                d.tree(id).map(|t| &t.root),
                "{id}"
            );
        }
        // the string table holds each string once
        let x = b.intern("A");
        assert_eq!(b.intern("A"), x);
        assert_eq!(&*b.strs[x as usize], "A");
    }

    /// A SubTree body replayed from its template builds what building it from the
    /// document builds: instances remapping ports to literals, to parent keys, leaving
    /// them unset, autoremapped; a port default naming a key; and bodies that cannot be
    /// replayed (a SubTree inside, a count read from the blackboard).
    #[test]
    fn replayed_subtrees_build_what_the_document_builds() {
        let kv = |k: &str, v: &str| (k.to_string(), v.to_string());
        let act = |ports: &[(&str, &str)]| Node::leaf("Act", ports.iter().map(|(k, v)| kv(k, v)));
        let skill = Node::fallback(vec![
            Node::leaf("Cond", [kv("part", "{part}")]),
            Node::sequence(vec![
                act(&[("part", "{part}"), ("arm", "{arm}"), ("lit", "v")]),
                act(&[("part", "{=}")]).named("defaulted"),
                Node::retry(2, act(&[("lit", "{other}"), ("part", "w")])),
            ]),
        ])
        .named("skill");
        let sub = |id: &str, remap: &[(&str, &str)]| {
            Node::subtree(id, remap.iter().map(|(k, v)| kv(k, v)))
        };
        let main = Node::sequence(vec![
            sub("Skill", &[("part", "pA"), ("arm", "{arm}")]),
            sub("Skill", &[("part", "pB")]),
            sub("Outer", &[("x", "pC")]),
            sub("Skill", &[("_autoremap", "true")]),
            sub("Counted", &[("n", "3")]),
            sub(
                "Skill",
                &[("part", "{arm}"), ("arm", "{part}"), ("other", "o")],
            ),
            sub("Counted", &[("n", "2")]),
        ]);
        let d = BehaviorTreeDoc {
            main_tree: "Main".into(),
            trees: vec![
                tree("Main", main),
                tree("Skill", skill),
                tree(
                    "Outer",
                    Node::sequence(vec![sub("Skill", &[("part", "{x}")])]),
                ),
                // reads its cycle count from the blackboard
                tree(
                    "Counted",
                    Node::builtin(Builtin::Repeat, vec![act(&[("part", "c")])])
                        .with_attr("num_cycles", "{n}"),
                ),
            ],
            models: vec![
                NodeManifest::new(
                    "Act",
                    NodeKind::Action,
                    vec![
                        PortManifest::input("part", "std::string", ""),
                        PortManifest::input("arm", "std::string", "").with_default("{arm}"),
                        PortManifest::input("lit", "std::string", "").with_default("d"),
                    ],
                ),
                NodeManifest::new(
                    "Cond",
                    NodeKind::Condition,
                    vec![PortManifest::input("part", "std::string", "")],
                ),
            ],
        };
        assert!(d.validate().is_empty(), "{:?}", d.validate());
        let fast = Tree::build_with(&d, true).unwrap();
        let slow = Tree::build_with(&d, false).unwrap();
        let (f, s) = (&*fast.shape, &*slow.shape);
        assert_eq!(f.defs, s.defs);
        assert_eq!(f.kids, s.kids);
        assert_eq!(f.leaves, s.leaves);
        assert_eq!(f.bindings, s.bindings);
        assert_eq!(f.strs, s.strs);
        assert_eq!(f.root_scope, s.root_scope);
        assert_eq!(fast.values, slow.values);
        assert!(fast.node_count() > 30);
        // Skill was replayed; Outer (a SubTree inside) and Counted (a count read from the
        // blackboard) were built from the document each time
        let mut b = Builder::new(&d, true);
        b.add(&d.trees[0].root, 0, NONE, 0);
        assert!(b.errs.is_empty());
        assert!(matches!(b.templates.get("Skill"), Some(Some(_))));
        assert!(matches!(b.templates.get("Outer"), Some(None)));
        assert!(matches!(b.templates.get("Counted"), Some(None)));
    }

    /// Labels, leaf IDs and ports read back through the string table.
    #[test]
    fn built_tree_reads_its_strings_back() {
        let d = doc();
        let t = Tree::build_validated(&d).unwrap();
        assert_eq!(t.label(0), "Sequence");
        let kids = t.children(0).to_vec();
        assert_eq!(kids.len(), 2);
        assert_eq!(t.leaf_id(kids[0]), Some("A"));
        assert_eq!(t.leaf_id(kids[1]), Some("C"));
        assert!(t.is_condition(kids[1]));
        assert_eq!(
            t.leaf_ports(kids[0]),
            vec![("key".to_string(), Some("v".to_string()))]
        );
        assert_eq!(t.path(kids[1]), "Sequence/C");
    }
}
