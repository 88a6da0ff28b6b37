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
# Cell layout (robot base frame, metres). The face sits to the robot's left of straight ahead and low, so that
# the face viewing point (0.3 m in front), the insertion approach and the push are all within the UR3's reach
# and away from its base-axis singularity for tilts up to 30 deg (config.py's default face_center puts the
# face-viewing flange pose on the base axis, which has no IK solution).
cell:
  face_center: [0.35, 0.15, 0.03]
  cartridge_gap_mm: 25       # the tray leaves a finger's room beside each cartridge (see config.CellSpec)
