# Settings shared by every helipad service (docker compose mounts config/ at /config
# and sets HELIPAD_SETTINGS=/config/helipad.yaml). Precedence, later wins: the
# dataclass defaults, this file, HELIPAD_* environment, command-line flags.
# A section applies to one service; top-level keys to all (vehicle, log_level,
# status_period_s). Unknown keys are errors, so a typo never silently does nothing.
#
# Only what differs from the code's defaults belongs here (a default restated here
# would silently override a later change in the code; tests/unit/test_config_defaults.py
# fails on one). `helipad config show` lists every setting, its value and where it came
# from; e.g.
#
#   bebop_bridge:
#     backend: bebop      # sim (default) | bebop | mavlink
#     pad: mat            # a built-in profile (paper, mat, orange, print) or a file from
#                         # `helipad pad learn`; the tracker, detector and ibvs sections too
#   ibvs:
#     max_speed_xy_mps: 0.5   # the servo and landing (helipad.servo_settings.ServoSettings,
#                             # which `helipad eval` reads from this section too)
#
# Every setting is at its default today:
{}
