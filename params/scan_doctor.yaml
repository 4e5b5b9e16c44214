# scan_doctor: checks that a lidar's scans are usable by the policy (see README, "Real robot").
scan_doctor:
  ros__parameters:
    report_period: 2.0      # s between reports, [0.1, 60]
    scan.beams: 100         # model input beams, [10, 4096]
    scan.fov: 4.18879       # rad (240 deg), centred ahead, [0.1, 2 pi]
    scan.range_min: 0.02    # m, [0, 10]
    scan.range_max: 5.6     # m, normalises to 1.0, [0.1, 100]
    scan.max_invalid_share: 0.5   # invalid share in the model's view that makes a scan UNUSABLE
    scan.max_too_close_share: 0.5   # too-close share in the model's view that makes it UNUSABLE
    min_coverage: 0.9       # warn below this share of the model's view covered, [0, 1]
    warn_too_close_share: 0.02   # warn above this share of too-close readings in view, [0, 1]
