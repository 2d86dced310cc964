# Settings shared by every helipad service (docker compose mounts config/ at /config
# and sets HELIPAD_SETTINGS=/config/helipad.yaml). Precedence, later wins: the
# dataclass defaults, this file, HELIPAD_* environment, command-line flags.
# A section applies to one service; top-level keys to all (vehicle, log_level,
# status_period_s). Unknown keys are errors, so a typo never silently does nothing.
log_level: INFO
status_period_s: 5.0

bebop_bridge:
  backend: sim          # sim | bebop
  scenario: static      # static | moving | wind | lowlight | sonar-noise | full
  seed: 0
  pad: paper            # a built-in profile (paper, mat) or a file from `helipad pad learn`
  max_speed_xy_mps: 1.0
  max_vz_mps: 0.5
  max_yaw_rate_radps: 0.8
  watchdog_s: 0.3

tracker:
  pad: paper
  search_hz: 5.0

detector:
  pad: paper

ibvs:
  pad: paper
  # The servo and landing settings (helipad.servo_settings.ServoSettings, which
  # `helipad eval` reads from this section too), e.g. law: paper, max_speed_xy_mps: 0.5,
  # reference_altitude_m, landing_yaw_deg, mount_offset_m: [0.10, 0.0, 0.0] (the
  # Bebop 2's nose camera, the default), land_error, settle_altitude_m, compensate_delay
  # (false: the servo acts on late frames as captured) ...
  # `helipad config show --service ibvs` lists them all, with where each value came from.
