# The mission of the paper's walk-through (Parashar et al., Listing 1, "Example Mission
# Description"): tile A (plain) on tile C, screw B through C into D; screwing B into C or D
# becomes impossible once A covers C, hence a1 and a2 are blocked by pA.
# Nominal order: C+D -> B+C+D -> A+B+C+D.
name: paper-example
parts:
  pA: plain-tile
  pB: screw0
  pC: tile-with-hole
  pD: tile-with-hole
attachments:
  a0: pA, pC
  a1: pB, pC
  a2: pB, pD
relations:
  blocked-by:
    a1: pA
    a2: pA
