# Field scale: emulsion cartridges of a tunnel charging job (Ø32 x 200 mm, 200 g) into Ø45 mm holes.
# A scalar is fixed; a [min, max] pair is sampled per run from the run's seed.
name: field
cartridges:
  diameter_mm: 32
  length_mm: 200
  mass_g: 200
  colors: [yellow, off-white]
  count: 6
face:
  color: silver-gray          # yellow | reddish-brown | silver-gray | "#rrggbb"
  tilt_deg: [0, 30]           # face inclination seen by the camera (about the world y-axis, top leaning away)
  relief_mm: [0, 3]           # amplitude of the rock relief
  holes: {diameter_mm: 45, depth_mm: 250, rows: 2, cols: 3, spacing_mm: 110}
lighting: {lux: [90, 120]}
camera: {depth_noise: d435i}  # none | d435i
# Cell layout (robot base frame, metres): the face 0.30 m ahead of the robot and 0.24 m to its left, low. The
# push to depth of every hole then keeps the flange out of the UR3's unreachable core round its base axis (the
# nearest column's axis passes 0.13 m from it) and the far column within reach: benchmarks/cell_reach.py plans
# the fills of 71 of the 72 holes in the cells of seeds 100-111 (at the earlier centre (0.35, 0.15), 48 of 72:
# the column nearest the base was refused in every cell). config.py's default face_center puts the
# face-viewing flange pose on the base axis, which has no IK solution.
cell:
  face_center: [0.30, 0.24, 0.03]
  cartridge_gap_mm: 25       # the tray leaves a finger's room beside each cartridge (see config.CellSpec)
  # Empty-hand straight moves up to 0.8 m/s and 3.5 m/s^2, joint moves up to 12 rad/s^2 (a UR3 allows 1 m/s; its
  # moveL/moveJ defaults are 1.2 m/s^2 and 1.4 rad/s^2, its controller accepts far more); with a cartridge in the
  # hand the controller keeps 0.4 m/s, 1.2 m/s^2 and 3.2 rad/s^2 (ControllerConfig.held_tcp_speed, held_joint_*).
  # The pick's last 3 cm at 0.1 m/s. Field seeds 101-104 ran 21.36 s a cycle at 0.5 m/s and 1.2 m/s^2, 20.30 s at
  # 0.8 m/s and 2.5 m/s^2; seeds 101-108 (the base unwound, ControllerConfig.base_centre) 20.10 s so, 19.66 s at
  # 3.5 m/s^2 and 12 rad/s^2.
  limits: {max_tcp_speed: 0.8, max_tcp_acceleration: 3.5, max_joint_acceleration: 12.0, approach_speed: 0.1}
