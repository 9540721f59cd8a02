# What hand-eye and intrinsics errors cost CL-HBVS, Ad-HBVS and 2.5-D VS (docs/studies.md):
#   python -m clhbvs_ros.sweep --study config/studies/calibration_sensitivity.yaml --out DIR
#   (and --scenario config/scenarios/NAME.yaml for the gallery)
# Only the controller's belief is perturbed (its flange_T_camera or K); the plant images
# with the truth (scenario camera.true_flange_T_camera, true_K). One error at a time, from
# the scenario's own start and x_hat0 (no random draw: one sample), to its first reference.
study:
  name: calibration_sensitivity
  scenario: paper.yaml
  duration_s: 15.0                   # the first segment, shortened (converged by 11.6 s)
  samples: 1
  seed: 0
  draw:
    joint_perturbation_rad: 0.0
  grid:
    controller: [cl, ad, 2.5d]
    calibration_error: [none, rotation_deg=0.5, rotation_deg=2, rotation_deg=5,
                        translation_mm=5, translation_mm=20, K_pct=2, K_pct=5]
  fixed:
    torque_limits: true
    latency_compensation: true
