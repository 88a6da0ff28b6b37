# Variety: a family of cells, one per seed, for measuring the controller on cells nobody tuned it on. Each seed
# draws (config.VarietySpec, Scenario.for_seed): the kit, field (Ø32 x 200 mm cartridges into Ø45 mm holes) or lab
# (Ø7 and Ø9 x 80 mm into Ø12 and Ø14 mm holes), with its networks; the hole grid (rows x columns x spacing, up to
# three rows); the face's centre within the envelope below, in front of the robot and to its left, and its turn
# about the vertical; the face's colour; the number of cartridges and how they lie on the platform (scattered, or
# side by side as from a tray). On top, as in every scenario, each seed samples the face's inclination (its tilt,
# which the controller does not know), its relief and the light.
#
# The envelope is where the shipped cells' face stands (0.30, 0.24, 0.03 m: benchmarks/cell_reach.py, docs/results.md
# "The cell layout") give or take a few centimetres: a UR3 does not reach much further (at (0.35, 0.22) the far
# column of a field face leaves its reach; at (0.35, 0.15) the near column meets its unreachable core). Holes the
# arm cannot charge from the platform are refused up front by the reach survey, each with its reason. A draw that
# puts the face wall (the plane through the face's centre, turned) within 0.10 m of the robot's flange at home is
# drawn again (config.HOME_WALL_CLEARANCE: the wrist camera's housing would touch the wall at home).
name: variety
cartridges: {diameter_mm: 32, length_mm: 200, mass_g: 200, colors: [yellow, off-white], count: 5}
face:
  color: silver-gray
  tilt_deg: [0, 30]
  relief_mm: [0, 3]
  holes: {diameter_mm: 45, depth_mm: 250, rows: 2, cols: 3, spacing_mm: 110}
lighting: {lux: [90, 120]}
camera: {depth_noise: d435i}
cell:
  face_center: [0.30, 0.24, 0.03]
  cartridge_gap_mm: 25
  limits: {max_tcp_speed: 0.8, max_tcp_acceleration: 3.5, max_joint_acceleration: 12.0, approach_speed: 0.1}
variety:
  face_center: {x: [0.28, 0.32], y: [0.21, 0.27], z: [-0.02, 0.06]}
  face_yaw_deg: [-8, 8]
  face_colors: [silver-gray, reddish-brown, yellow]
  cartridge_layouts: [scattered, parallel]
  cartridge_gap_mm: [22, 30]
  kits:
    - name: field
      cartridges:
        - {diameter_mm: 32, length_mm: 200, mass_g: 200, colors: [yellow, off-white], count: [3, 6]}
      holes: {diameter_mm: 45, depth_mm: 250, rows: [2, 3], cols: [2, 3], spacing_mm: [100, 120]}
      relief_mm: [0, 3]
      models: {grasp: explosive-simam-grcnn, holes: holes-yolov8n}
    - name: lab
      cartridges:
        - {diameter_mm: 7, length_mm: 80, mass_g: 3, colors: [yellow, off-white], count: [1, 3]}
        - {diameter_mm: 9, length_mm: 80, mass_g: 5, colors: [yellow, orange], count: [1, 3]}
      holes: {diameter_mm: [12, 14], depth_mm: 100, rows: [2, 3], cols: [2, 4], spacing_mm: [45, 60]}
      relief_mm: [0, 1.5]
      models: {grasp: explosive-grcnn, holes: holes-yolov8n-lab}
