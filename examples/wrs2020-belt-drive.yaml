# WRS 2020 assembly challenge: the belt drive unit (the "known" assembly set).
# Parts and mates from the public o2ac assembly database (o2ac/o2ac-ur,
# catkin_ws/src/o2ac_assembly_database/config/wrs_assembly_2020: parts_list.yaml,
# frames_to_mate.csv); part types from kb/catalog.ttl.
#
# Conventions
# - The first part of an attachment is the moving part (brought to the others).
# - approach: the direction the moving part travels, in the assembly frame (task plane x-y,
#   z up, front facing -y): top = -z (moving down), front = +y (inserted from the front, so
#   the right arm gets it), back = -y (from behind the plates). Left out where the motion is
#   not fixed by the product.
# - Layout: the base lies on the table; both L-plates stand on it with their flanges screwed
#   from the top; their front faces look at the robot. The motor sits behind the motor plate
#   (its shaft through the plate to the front); the bearing housing, shaft front end, pulleys,
#   belt and idler are in front of the plates; the end cap, washer and nut are behind.
#
# Ordering, expressed ONLY through blocked-by (as the paper does): "a blocked-by p" means that
# once any attachment involving p is done, a is impossible, so a must precede every other
# attachment involving p. Intended order (o2ac sequence):
#   base -> panels -> bearing -> motor -> motor pulley ;  bearing -> shaft -> end cap
#   -> bearing spacer -> output pulley -> idler -> belt.
# Each link is produced by one blocked-by (the "why" is in the comment next to it).
# Checked by hand and by script: the must-precede graph is acyclic and the order above is one
# of its topological orders.

name: wrs2020-belt-drive

parts:
  base: base-plate
  motor_plate: l-plate
  bearing_plate: bearing-plate
  screw_mp1: screw-m4          # motor plate to base
  screw_mp2: screw-m4
  screw_bp1: screw-m4          # bearing plate to base
  screw_bp2: screw-m4
  bearing_housing: bearing-housing
  screw_bh1: screw-m4          # bearing housing to bearing plate
  screw_bh2: screw-m4
  screw_bh3: screw-m4
  screw_bh4: screw-m4
  motor: geared-motor
  screw_m1: screw-m3           # motor to motor plate
  screw_m2: screw-m3
  screw_m3: screw-m3
  screw_m4: screw-m3
  screw_m5: screw-m3
  screw_m6: screw-m3
  motor_pulley: motor-pulley
  set_screw: set-screw-m3      # locks the motor pulley on the shaft tip
  shaft: shaft
  end_cap: end-cap
  screw_ec: screw-m4           # end cap to shaft
  bearing_spacer: bearing-spacer
  output_pulley: output-pulley
  screw_op1: screw-m3          # output pulley clamp screws
  screw_op2: screw-m3
  idler_pin: idler-pin
  idler_spacer: idler-spacer
  idler_pulley: idler-pulley
  washer: washer-m6
  nut: nut-m6
  belt: round-belt

attachments:
  # --- panels: each L-plate is placed on the base, then screwed with two M4x10 from the top
  motor_plate_on_base: {parts: [motor_plate, base], type: placing, approach: top}
  motor_plate_screw1: {parts: [screw_mp1, motor_plate, base], type: screwing, approach: top}
  motor_plate_screw2: {parts: [screw_mp2, motor_plate, base], type: screwing, approach: top}
  bearing_plate_on_base: {parts: [bearing_plate, base], type: placing, approach: top}
  bearing_plate_screw1: {parts: [screw_bp1, bearing_plate, base], type: screwing, approach: top}
  bearing_plate_screw2: {parts: [screw_bp2, bearing_plate, base], type: screwing, approach: top}

  # --- bearing: the housing's body into the bearing plate's front hole, four M4 from the front
  bearing_in_plate: {parts: [bearing_housing, bearing_plate], type: cylindrical-insertion, approach: front}
  bearing_screw1: {parts: [screw_bh1, bearing_housing, bearing_plate], type: screwing, approach: front}
  bearing_screw2: {parts: [screw_bh2, bearing_housing, bearing_plate], type: screwing, approach: front}
  bearing_screw3: {parts: [screw_bh3, bearing_housing, bearing_plate], type: screwing, approach: front}
  bearing_screw4: {parts: [screw_bh4, bearing_housing, bearing_plate], type: screwing, approach: front}

  # --- motor: from behind into the motor plate's back hole, six M3x10 from the front
  motor_on_plate: {parts: [motor, motor_plate], type: cylindrical-insertion, approach: back}
  motor_screw1: {parts: [screw_m1, motor_plate, motor], type: screwing, approach: front}
  motor_screw2: {parts: [screw_m2, motor_plate, motor], type: screwing, approach: front}
  motor_screw3: {parts: [screw_m3, motor_plate, motor], type: screwing, approach: front}
  motor_screw4: {parts: [screw_m4, motor_plate, motor], type: screwing, approach: front}
  motor_screw5: {parts: [screw_m5, motor_plate, motor], type: screwing, approach: front}
  motor_screw6: {parts: [screw_m6, motor_plate, motor], type: screwing, approach: front}

  # --- motor pulley: onto the motor's shaft tip from the front, locked by an M3x6 set screw
  motor_pulley_on_shaft: {parts: [motor_pulley, motor], type: cylindrical-insertion, approach: front}
  motor_pulley_set_screw: {parts: [set_screw, motor_pulley], type: screwing, approach: top}

  # --- output shaft: into the bearing from the front; end cap and its M4 screw from the back
  shaft_in_bearing: {parts: [shaft, bearing_housing], type: cylindrical-insertion, approach: front}
  end_cap_on_shaft: {parts: [end_cap, shaft], type: cylindrical-insertion, approach: back}
  end_cap_screw: {parts: [screw_ec, end_cap, shaft], type: screwing, approach: back}

  # --- bearing spacer and output pulley on the shaft's front end; two clamp screws
  spacer_on_shaft: {parts: [bearing_spacer, shaft], type: cylindrical-insertion, approach: front}
  output_pulley_on_shaft: {parts: [output_pulley, shaft], type: cylindrical-insertion, approach: front}
  output_pulley_clamp1: {parts: [screw_op1, output_pulley], type: screwing, approach: top}
  output_pulley_clamp2: {parts: [screw_op2, output_pulley], type: screwing, approach: top}

  # --- idler: the pin, carrying the idler pulley and spacer held at the slot, goes through
  #     the bearing plate's slot from the front; washer and nut go on from the back while the
  #     pin is held (stability-dependence below)
  idler_pin_in_slot: {parts: [idler_pin, idler_pulley, idler_spacer, bearing_plate], type: cylindrical-insertion, approach: front}
  idler_washer_on_pin: {parts: [washer, idler_pin], type: cylindrical-insertion, approach: back}
  idler_nut_on_pin: {parts: [nut, idler_pin], type: screwing, approach: back}

  # --- belt: over the motor, output and idler pulleys (one attachment, four parts)
  belt_on_pulleys: {parts: [belt, motor_pulley, output_pulley, idler_pulley], type: mounting, approach: front}

relations:
  blocked-by:
    # panels: a plate is placed before its screws go in
    motor_plate_on_base: [screw_mp1, screw_mp2]
    bearing_plate_on_base: [screw_bp1, screw_bp2]
    # panels before bearing and motor: both plates are fixed while the base is free to reach
    motor_plate_screw1: [bearing_housing, motor]
    motor_plate_screw2: [bearing_housing, motor]
    bearing_plate_screw1: [bearing_housing, motor]
    bearing_plate_screw2: [bearing_housing, motor]
    # bearing: inserted before its screws; screwed tight before the motor goes on and before
    # the shaft is pushed into it
    bearing_in_plate: [screw_bh1, screw_bh2, screw_bh3, screw_bh4]
    bearing_screw1: [motor, shaft]
    bearing_screw2: [motor, shaft]
    bearing_screw3: [motor, shaft]
    bearing_screw4: [motor, shaft]
    # motor: inserted before its screws; fixed before the pulley is pushed onto its shaft
    motor_on_plate: [screw_m1, screw_m2, screw_m3, screw_m4, screw_m5, screw_m6]
    motor_screw1: motor_pulley
    motor_screw2: motor_pulley
    motor_screw3: motor_pulley
    motor_screw4: motor_pulley
    motor_screw5: motor_pulley
    motor_screw6: motor_pulley
    # motor pulley: on the tip before its set screw; locked before the belt covers it
    motor_pulley_on_shaft: set_screw
    motor_pulley_set_screw: belt
    # shaft: in the bearing before the end cap and the spacer go on its ends
    shaft_in_bearing: [end_cap, bearing_spacer]
    end_cap_on_shaft: screw_ec
    # the shaft is retained axially before the spacer and pulley are pushed onto its front
    end_cap_screw: bearing_spacer
    # spacer before the output pulley (the pulley would block the spacer's way onto the shaft)
    spacer_on_shaft: output_pulley
    output_pulley_on_shaft: [screw_op1, screw_op2]
    # the clamp screws are reached before the idler stands next to the output pulley
    output_pulley_clamp1: idler_pin
    output_pulley_clamp2: idler_pin
    # idler: pin through the slot before the washer, washer before the nut
    idler_pin_in_slot: washer
    idler_washer_on_pin: nut
    # the idler is fixed before the belt is tensioned over it
    idler_nut_on_pin: belt

  stability-dependence:
    # the pin must be held through the slot while the washer and nut are put on behind
    # (the WRC "three-part" coordination task); done as one complex attachment
    - [idler_pin_in_slot, idler_washer_on_pin, idler_nut_on_pin]

# Where the round parts end up, in the assembly frame (mm; shapes in kb/shapes.ttl). From
# these, geometry derives blocked-by relations (`asmkb geometry`) that the planner uses with
# the declared ones; here they agree. Placed: the output shaft group, the output pulley's
# clamp screws, and the motor with its pulley and screws. Not placed (their shapes are
# bounding boxes or their places are not fixed by the product): the plates, the base, the
# belt, the idler group and the other screws.
# - Output shaft group: the shaft's axis runs along y at x 0, z 60. The round parts' x axis
#   (the catalog's axis) points to -y, a quarter turn about z (qz -0.7071068, qw 0.7071068).
#   Along y: output pulley -24..-4, spacer -4..0, bearing housing 0..30, end cap 30..35, the
#   shaft -45..30. The clamp screws stand on the pulley's top (z 91) and go down into it.
# - Motor group at x -100, z 60: the motor's gearbox face at y 0 (the motor plate's back
#   face), its body behind (part z to +y: qx -0.7071068); its pulley in front, y -20..-8;
#   the set screw on the pulley's top (z 76); the six M3 screws from the front (part -z to
#   +y: qx 0.7071068) on a 12 mm radius around the motor's axis, seats at the plate's front
#   face (y -5), so that the pulley covers them.
placements:
  bearing_housing: {x: 0, y: 30, z: 60, qz: -0.7071068, qw: 0.7071068}
  shaft: {x: 0, y: -7.5, z: 60, qz: -0.7071068, qw: 0.7071068}
  end_cap: {x: 0, y: 32.5, z: 60, qz: -0.7071068, qw: 0.7071068}
  bearing_spacer: {x: 0, y: -2, z: 60, qz: -0.7071068, qw: 0.7071068}
  output_pulley: {x: 0, y: -14, z: 60, qz: -0.7071068, qw: 0.7071068}
  screw_op1: {x: 0, y: -18, z: 91}
  screw_op2: {x: 0, y: -10, z: 91}
  motor: {x: -100, y: 0, z: 60, qx: -0.7071068, qw: 0.7071068}
  motor_pulley: {x: -100, y: -14, z: 60, qz: -0.7071068, qw: 0.7071068}
  set_screw: {x: -100, y: -14, z: 76}
  screw_m1: {x: -88, y: -5, z: 60, qx: 0.7071068, qw: 0.7071068}
  screw_m2: {x: -94, y: -5, z: 70.392, qx: 0.7071068, qw: 0.7071068}
  screw_m3: {x: -106, y: -5, z: 70.392, qx: 0.7071068, qw: 0.7071068}
  screw_m4: {x: -112, y: -5, z: 60, qx: 0.7071068, qw: 0.7071068}
  screw_m5: {x: -106, y: -5, z: 49.608, qx: 0.7071068, qw: 0.7071068}
  screw_m6: {x: -94, y: -5, z: 49.608, qx: 0.7071068, qw: 0.7071068}
