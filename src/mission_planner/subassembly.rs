//! A step's subassembly as a persistent, shared structure, and the union-find that
//! builds one per step.
//!
//! On a one-product mission every step's subassembly is the product so far, so listing
//! each step's members costs n²/2 (200 MB of `u32` at 10,000 parts). Instead a
//! subassembly is a tree of shared [`Piece`]s: each piece holds the parts newly joined
//! when it was made and links to the earlier pieces it merged (the size is kept aside).
//! Building a step's subassembly costs the parts and pieces its component gathered
//! since its last subassembly (one union-find root keeps them, merged small into
//! large), so a plan's subassemblies take O(n log n) in all; the sorted member list is
//! computed only when asked for ([`Subassembly::iter`], [`Subassembly::join`], ...),
//! i.e. when the plan is rendered. A piece is shared by every later step that contains
//! it, and all of a plan's steps share one table of part names.

use std::fmt;
use std::sync::Arc;

use petgraph::unionfind::UnionFind;

/// A step's subassembly: a set of part ids, listed in sorted order.
///
/// Cloning shares the structure (no copy of the members). Equality is equality of the
/// part sets.
#[derive(Clone)]
pub struct Subassembly {
    /// Part names sorted (a part's rank indexes them), shared by every step of a plan.
    names: Arc<Names>,
    len: usize,
    root: Option<Piece>,
}

/// A piece of a subassembly, in one allocation: part ranks and the disjoint pieces
/// merged with them.
#[derive(Clone)]
struct Piece(Arc<[Item]>);

enum Item {
    Part(u32),
    Piece(Piece),
}

impl Piece {
    /// Moves the pieces it holds onto `out` if this is their last holder.
    fn give_pieces(&mut self, out: &mut Vec<Piece>) {
        if let Some(items) = Arc::get_mut(&mut self.0) {
            for item in items.iter_mut() {
                if let Item::Piece(_) = item
                    && let Item::Piece(p) = std::mem::replace(item, Item::Part(0))
                {
                    out.push(p);
                }
            }
        }
    }
}

impl Drop for Piece {
    /// Without recursion: a chain mission makes a chain of pieces as long as the plan.
    fn drop(&mut self) {
        let mut stack = Vec::new();
        self.give_pieces(&mut stack);
        while let Some(mut piece) = stack.pop() {
            piece.give_pieces(&mut stack);
        }
    }
}

/// Part ids in sorted order, in one string: id `r` is `text[end[r - 1]..end[r]]`.
struct Names {
    text: String,
    end: Box<[usize]>,
}

impl Names {
    fn new<'a>(sorted: impl IntoIterator<Item = &'a str>) -> Names {
        let mut text = String::new();
        let mut end = Vec::new();
        for name in sorted {
            text.push_str(name);
            end.push(text.len());
        }
        Names {
            text,
            end: end.into(),
        }
    }

    fn len(&self) -> usize {
        self.end.len()
    }

    fn get(&self, r: u32) -> &str {
        let r = r as usize;
        let start = if r == 0 { 0 } else { self.end[r - 1] };
        &self.text[start..self.end[r]]
    }
}

impl Subassembly {
    /// A subassembly of its own of the parts `parts` (duplicates are dropped).
    pub fn from_names<S: Into<String>>(parts: impl IntoIterator<Item = S>) -> Subassembly {
        let mut names: Vec<String> = parts.into_iter().map(Into::into).collect();
        names.sort_unstable();
        names.dedup();
        let len = names.len();
        let root = (len > 0).then(|| Piece((0..len as u32).map(Item::Part).collect()));
        Subassembly {
            names: Arc::new(Names::new(names.iter().map(String::as_str))),
            len,
            root,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The part ids, in sorted order. Each call collects and sorts the members.
    pub fn iter(&self) -> impl Iterator<Item = &str> + '_ {
        self.sorted_ranks().into_iter().map(|r| self.names.get(r))
    }

    pub fn contains(&self, part: &str) -> bool {
        let mut found = false;
        self.each_rank(|r| found |= self.names.get(r) == part);
        found
    }

    /// `pB+pC+pD` with `sep` = `+`.
    pub fn join(&self, sep: &str) -> String {
        let ranks = self.sorted_ranks();
        let bytes: usize = ranks.iter().map(|&r| self.names.get(r).len()).sum();
        let mut s = String::with_capacity(bytes + sep.len() * ranks.len().saturating_sub(1));
        for (i, &r) in ranks.iter().enumerate() {
            if i > 0 {
                s.push_str(sep);
            }
            s.push_str(self.names.get(r));
        }
        s
    }

    pub fn to_vec(&self) -> Vec<String> {
        self.iter().map(str::to_string).collect()
    }

    /// Calls `f` on every member's rank, in no particular order.
    fn each_rank(&self, mut f: impl FnMut(u32)) {
        let mut stack: Vec<&[Item]> = self.root.iter().map(|p| &p.0[..]).collect();
        while let Some(items) = stack.pop() {
            for item in items {
                match item {
                    Item::Part(r) => f(*r),
                    Item::Piece(p) => stack.push(&p.0),
                }
            }
        }
    }

    /// The members' ranks, ascending: a bit set over all the plan's parts when the
    /// subassembly is dense enough, else a sort.
    fn sorted_ranks(&self) -> Vec<u32> {
        let mut ranks = Vec::with_capacity(self.len);
        self.each_rank(|r| ranks.push(r));
        let n = self.names.len();
        if ranks.len() * 16 < n {
            ranks.sort_unstable();
            return ranks;
        }
        let mut bits = vec![0u64; n.div_ceil(64)];
        for &r in &ranks {
            bits[r as usize / 64] |= 1 << (r % 64);
        }
        ranks.clear();
        for (w, &word) in bits.iter().enumerate() {
            let mut word = word;
            while word != 0 {
                ranks.push((w * 64) as u32 + word.trailing_zeros());
                word &= word - 1;
            }
        }
        ranks
    }
}

impl PartialEq for Subassembly {
    fn eq(&self, other: &Subassembly) -> bool {
        if self.len() != other.len() {
            return false;
        }
        match (&self.root, &other.root) {
            (Some(a), Some(b))
                if Arc::ptr_eq(&a.0, &b.0) && Arc::ptr_eq(&self.names, &other.names) =>
            {
                true
            }
            _ if Arc::ptr_eq(&self.names, &other.names) => {
                self.sorted_ranks() == other.sorted_ranks()
            }
            _ => self.iter().eq(other.iter()),
        }
    }
}

impl fmt::Debug for Subassembly {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Subassembly")?;
        f.debug_list().entries(self.iter()).finish()
    }
}

/// What a component's next subassembly is made of: parts not yet in any piece, and the
/// pieces merged into it since (a component's own last subassembly is one of them).
#[derive(Clone, Default)]
struct Pending {
    own: Vec<u32>,
    pieces: Vec<Piece>,
    /// Parts of the component; 0 for a part joined to nothing yet (its lists are empty
    /// too: it stands for the part itself, see [`Components::touch`]).
    len: usize,
}

impl Pending {
    fn pieces(&self) -> usize {
        self.own.len() + self.pieces.len()
    }
}

/// The parts joined so far: a union-find whose roots keep their [`Pending`] pieces
/// (merged small into large).
#[derive(Clone)]
pub(crate) struct Components {
    uf: UnionFind<u32>,
    /// The rank of each part (its index in `names`).
    rank: Vec<u32>,
    names: Arc<Names>,
    pending: Vec<Pending>,
}

impl Components {
    /// All `parts` apart.
    pub fn new(parts: &[String]) -> Components {
        let rank = ranks(parts);
        let mut by_rank = vec![0u32; parts.len()];
        for (p, &r) in rank.iter().enumerate() {
            by_rank[r as usize] = p as u32;
        }
        let names = Names::new(by_rank.iter().map(|&p| parts[p as usize].as_str()));
        Components {
            uf: UnionFind::new(parts.len()),
            rank,
            names: Arc::new(names),
            pending: vec![Pending::default(); parts.len()],
        }
    }

    /// Every part apart again.
    pub fn reset(&mut self) {
        let n = self.pending.len();
        self.uf = UnionFind::new(n);
        self.pending.clear();
        self.pending.resize(n, Pending::default());
    }

    /// The rank of part `p` in the order of part ids.
    pub fn rank(&self, p: u32) -> u32 {
        self.rank[p as usize]
    }

    /// Joins `parts` into one component.
    pub fn join(&mut self, parts: &[u32]) {
        for &p in parts.iter().skip(1) {
            self.union(parts[0], p);
        }
    }

    /// Gives a part joined to nothing yet its lists.
    fn touch(&mut self, root: u32) {
        let p = &mut self.pending[root as usize];
        if p.len == 0 {
            p.own.push(self.rank[root as usize]);
            p.len = 1;
        }
    }

    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.uf.find_mut(a), self.uf.find_mut(b));
        if ra == rb {
            return;
        }
        self.uf.union(ra, rb);
        let root = self.uf.find_mut(ra);
        let other = if root == ra { rb } else { ra };
        let mut big = (std::mem::take(&mut self.pending[root as usize]), root);
        let mut small = (std::mem::take(&mut self.pending[other as usize]), other);
        // merge small into large; a part joined to nothing yet (no lists) counts as one
        // piece, and never holds the merged lists when the other side has some
        let weight = |p: &Pending| if p.len == 0 { 1 } else { p.pieces() };
        let (wb, ws) = (weight(&big.0), weight(&small.0));
        if wb < ws || (wb == ws && big.0.len == 0) {
            std::mem::swap(&mut big, &mut small);
        }
        let (mut into, mut from) = (big.0, small.0);
        if into.len == 0 {
            into.own.push(self.rank[big.1 as usize]);
            into.len = 1;
        }
        if from.len == 0 {
            into.own.push(self.rank[small.1 as usize]);
            into.len += 1;
        } else {
            into.own.append(&mut from.own);
            into.pieces.append(&mut from.pieces);
            into.len += from.len;
        }
        self.pending[root as usize] = into;
    }

    /// The subassembly of the component whose root is `root`, as it is now: a new piece
    /// over its pending ones and parts, unless it is one piece already.
    fn freeze(&mut self, root: u32) -> Piece {
        self.touch(root);
        let p = &mut self.pending[root as usize];
        if let ([], [piece]) = (&p.own[..], &p.pieces[..]) {
            return piece.clone();
        }
        let own = p.own.drain(..).map(Item::Part);
        let piece = Piece(own.chain(p.pieces.drain(..).map(Item::Piece)).collect());
        p.pieces.push(piece.clone());
        piece
    }

    /// The subassembly made of the components of `parts` (empty when `parts` is).
    pub fn subassembly(&mut self, parts: &[u32]) -> Subassembly {
        let (len, root) = match parts {
            [] => (0, None),
            [first, rest @ ..] => {
                let r = self.uf.find_mut(*first);
                if rest.iter().all(|&p| self.uf.find_mut(p) == r) {
                    let piece = self.freeze(r);
                    (self.pending[r as usize].len, Some(piece))
                } else {
                    let mut roots: Vec<u32> = parts.iter().map(|&p| self.uf.find_mut(p)).collect();
                    roots.sort_unstable();
                    roots.dedup();
                    let pieces: Arc<[Item]> =
                        roots.iter().map(|&r| Item::Piece(self.freeze(r))).collect();
                    let len = roots.iter().map(|&r| self.pending[r as usize].len).sum();
                    (len, Some(Piece(pieces)))
                }
            }
        };
        Subassembly {
            names: self.names.clone(),
            len,
            root,
        }
    }
}

/// The rank of each part in the order of part ids (for sorted output). Sorted by the
/// ids' first eight bytes first (one integer comparison, no pointer to follow), whole
/// ids only between equal prefixes.
pub(crate) fn ranks(parts: &[String]) -> Vec<u32> {
    let prefix = |s: &str| {
        let mut b = [0u8; 8];
        let n = s.len().min(8);
        b[..n].copy_from_slice(&s.as_bytes()[..n]);
        u64::from_be_bytes(b)
    };
    let mut by_name: Vec<(u64, u32)> = (0..parts.len())
        .map(|i| (prefix(&parts[i]), i as u32))
        .collect();
    by_name.sort_unstable_by(|a, b| {
        a.0.cmp(&b.0)
            .then_with(|| parts[a.1 as usize].cmp(&parts[b.1 as usize]))
    });
    let mut rank = vec![0; parts.len()];
    for (r, &(_, i)) in by_name.iter().enumerate() {
        rank[i as usize] = r as u32;
    }
    rank
}
