# Lab scale, the paper's bench: two kinds of small cartridges (Ø7 and Ø9 mm, ~80 mm long, a few grams) into
# Ø12 and Ø14 mm holes (5 mm diametral clearance, inside the 4-8 mm that insertion needs in MuJoCo).
# Diameters in face.holes are cycled over the holes row by row: 12, 14, 12 / 14, 12, 14.
name: lab
cartridges:
  - {diameter_mm: 7, length_mm: 80, mass_g: 3, colors: [yellow, off-white], count: 3}
  - {diameter_mm: 9, length_mm: 80, mass_g: 5, colors: [yellow, orange], count: 3}
face:
  color: silver-gray
  tilt_deg: [0, 30]
  relief_mm: [0, 1.5]
  holes: {diameter_mm: [12, 14], depth_mm: 100, rows: 2, cols: 3, spacing_mm: 50}
lighting: {lux: [90, 120]}
camera: {depth_noise: d435i}
# Cell layout: as the field cell's (see field.yaml): benchmarks/cell_reach.py --scenario scenarios/lab.yaml plans
# every hole's fill in 4 sampled cells, 24 of 24 (at the earlier centre (0.35, 0.15), 16 of 24: the column
# nearest the base was refused).
cell:
  face_center: [0.30, 0.24, 0.03]
  cartridge_gap_mm: 25       # the tray leaves a finger's room beside each cartridge (see config.CellSpec)
  # Empty-hand straight moves up to 0.8 m/s and 3.5 m/s^2, joint moves up to 12 rad/s^2 (a UR3 allows 1 m/s), as
  # in the field cell; with a cartridge in the hand the controller keeps 0.4 m/s, 1.2 m/s^2 and 3.2 rad/s^2.
  limits: {max_tcp_speed: 0.8, max_tcp_acceleration: 3.5, max_joint_acceleration: 12.0}
  # The workspace box and keep-out zones follow from this layout (graspfill.cell_limits): the box's floor 5 cm
  # above the cell's floor (z = -0.45 m), so the bench's lower holes, whose pushes take the TCP below z = -0.05 m,
  # are not refused by the box (a fixed floor at -0.05 m refused 6 of 104 lab fills).
# The networks for this bench (docs/results.md): the field's hole detector finds 19 % of the lab's Ø12-14 mm
# holes (recall at confidence 0.6 on 100 held-out lab images), holes-yolov8n-lab (fine-tuned from it on 400 lab
# images, operating at 0.4) 93 % at precision 0.98; of the three grasp networks GRCNN detects the Ø7-9 mm
# cartridges best (rectangle metric 0.90 against SimAM-GRCNN's 0.18 and CBAM-GRCNN's 0.52, Table 6).
models: {grasp: explosive-grcnn, holes: holes-yolov8n-lab}
