# The scenario grid of `graspfill campaign --grid scenarios/grid.yaml`: every combination of one level per axis is
# a cell (3 x 2 x 2 x 2 x 2 = 48), each level an override of the base scenario's fields (mappings merged key by
# key, lists replaced; see graspfill.campaign.grid). Replicate k of every cell runs seed --seed + k.
base: field.yaml
trials_per_cell: 1
axes:
  face_color:                 # the paper's three rock colours
    yellow: {face: {color: yellow}}
    reddish-brown: {face: {color: reddish-brown}}
    silver-gray: {face: {color: silver-gray}}
  inclination:                # the summary's inclination bands, degrees
    0-15: {face: {tilt_deg: [0, 15]}}
    15-30: {face: {tilt_deg: [15, 30]}}
  lighting:                   # below the paper's best range, and in it (lux)
    60-90: {lighting: {lux: [60, 89]}}
    90-120: {lighting: {lux: [90, 120]}}
  cartridge:                  # the field's Ø32 mm cartridge and a thinner Ø25 mm one, same tray of six
    d32: {cartridges: [{diameter_mm: 32, length_mm: 200, mass_g: 200, colors: [yellow, off-white], count: 6}]}
    d25: {cartridges: [{diameter_mm: 25, length_mm: 200, mass_g: 125, colors: [yellow, off-white], count: 6}]}
  layout:                     # the hole grid on the face (same spacing, centred on face_center)
    2x3: {face: {holes: {rows: 2, cols: 3}}}
    2x2: {face: {holes: {rows: 2, cols: 2}}}
