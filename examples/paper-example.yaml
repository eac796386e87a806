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
# Where each part ends up, in the assembly frame (mm; shapes in kb/shapes.ttl, whose tiles
# have their frame at a corner): D on the table, C on D, A glued on C over the hole, the
# screw B through C into D with its head's seat on C's top face. From these, geometry
# derives Listing 1's blocked-by relations (`asmkb geometry examples/paper-example.yaml`).
placements:
  pD: {x: 0, y: 0, z: 0}
  pC: {x: 0, y: 0, z: 5}
  pA: {x: 0, y: 0, z: 10}
  pB: {x: 25, y: 25, z: 10}
