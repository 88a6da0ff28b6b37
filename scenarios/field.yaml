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
