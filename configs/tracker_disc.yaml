# Tracker for a coloured disc (the paper's marker) on a white card, centred over the axle.
tracker:
  marker:
    kind: disc
    size_m: 0.06            # disc diameter, m
    height_m: 0.09          # disc surface above the floor, m
    disc_hsv: [0, 200, 200] # nominal colour, OpenCV HSV (H 0..179); 0 = red
  roi_half_px: 40
  disc:
    hue_tolerance: 12
    min_saturation: 90
    min_value: 50
    min_area_px: 12
    max_area_px: 20000
    min_roundness: 0.6
