"""The ``sim`` backend: the simulated world (``helipad.sim``) flown in wall-clock time.

The world (dynamics, wind, a possibly moving pad) integrates at 240 Hz up to the
current wall time at every ``poll``; the camera renders at ``fps`` (856x480 Bebop
intrinsics) and the altitude and speed sensors sample at 5 Hz. If rendering falls
behind, frames whose instant has passed are skipped (counted in ``frames_skipped``),
never queued: a real camera does not wait either.

Frame stamps (the latency definition): a frame's ``stamp_ns`` is its capture, the due
instant whose world it shows, as on a real drone the exposure. It reaches the bridge
later, through the video link of the trial (``helipad.sim.video``: latency with jitter,
burst losses; ideal but for the ``bebop`` scenario or a ``video_latency_ms``), and never
before its render is done: the bridge's frame -> command latency is capture -> command,
and with an ideal link it holds the simulator's render time (about 9 ms at 856x480, an
artefact of simulating; ``render_ms``: wall milliseconds of the last renders, reported on
``bridge/status`` as ``render_p50_ms`` / ``render_p95_ms``). A lost frame is not
numbered, as the Bebop backend numbers only the frames it decodes.

H.264 (the scenario's ``video_bitrate_kbps``; ``bebop``: the drone's 2.5 Mbit/s): each
rendered frame is encoded (``helipad.h264.VideoCodec``) and the published frame is the
decoded picture, after its codec time; a frame the link loses is still rendered and
encoded when it is the newest of its poll (the drone's encoder never knows of the loss),
so the frames after it decode with artefacts until the next IDR. A frame the decoder
makes nothing of (the stream's first IDR lost) is not published
(``frames_undecodable``). Without a codec a lost frame is not rendered either.
``sim/truth`` for a frame carries the frame's seq and stamp and the world state at its
capture; it is published when the frame is captured (ground truth crosses no Wi-Fi).

Altitude stamps follow the same rule: a reading is stamped at its sampling instant, a
due frame instant. Readings are sampled in the poll that captures the frame of their
instant, and a frame is published in that poll or a later one, after the readings
(``Telemetry`` lists altitudes first). So every reading stamped at or before a frame is
published before that frame, and the ibvs's "latest altitude at or before the frame's
stamp" never depends on which of two messages won a race: a replay reproduces it
exactly, even when the live bridge ran late.

Commands: ``send_pcmd`` hands the PCMD to the trial's command link (``command_link``:
the Wi-Fi hop to the vehicle, latency with jitter, burst losses; ideal but for
``bebop``); the simulated drone flies it from its arrival, and a lost one never arrives.

Clock: ``clock_ns()`` is a sim clock anchored at ``start()`` on the wall clock
(``time.time_ns()`` then) and advanced by ``time.monotonic_ns()``, so every stamp is
a plausible epoch time and the bridge's latency ``clock_ns() - cmd.stamp_ns`` is
measured on the same clock as the frame stamps.

The trial (start pose, pad motion, wind, sensor errors, image conditions) is drawn
by ``helipad.sim.scenarios.sample_trial`` from the scenario and the seed. The drone
starts landed under the trial's start position; the take-off climbs to the trial's
start altitude (standing for the operator flying it up to where the trial begins).
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.h264 import VideoCodec
from helipad.pad import PadSpec
from helipad.pcmd import HOVER, Pcmd
from helipad.render import make_background, render_view
from helipad.sim.dynamics import DroneParams, DroneState
from helipad.sim.scenarios import DEFAULT_SCENARIO, get_scenario, sample_trial
from helipad.sim.sensors import AltitudeSensor, SpeedSensor
from helipad.sim.video import VideoLink
from helipad.sim.world import Truth, World
from schemas import SimTruth
from services.bebop_bridge.backend import AltitudeReading, Frame, Telemetry

PHYSICS_HZ = 240
#: Render times kept for ``render_ms`` (the last 10 s at 30 fps).
RENDER_SAMPLES = 300
#: A frame due within this much of now is due now: float sums of 1/fps never land
#: exactly on a clock's nanosecond, and waiting out a sub-microsecond gap only spins.
DUE_TOLERANCE_S = 1e-6
#: Take-off climb rate of the simulated drone (the Bebop climbs at about its max vertical speed).
TAKEOFF_SPEED_MPS = 1.0


#: A piloting command older than this is replaced by hover, as the Bebop client does
#: (``ClientConfig.pcmd_max_age_s``): if the bridge itself stalls, the simulated drone
#: stops obeying its last command instead of flying it into the ground.
PCMD_MAX_AGE_S = 0.5


class SimBackend:
    """The simulator behind the ``Backend`` interface.

    Parameters
    ----------
    pad : PadSpec
        The pad profile drawn in the world.
    scenario : str
        Name in ``helipad.sim.scenarios.SCENARIOS``.
    seed : int
        Trial seed.
    fps : float
        Camera rate (30).
    camera : CameraIntrinsics
        Intrinsics of the simulated camera.
    color : bool
        Render BGR frames instead of grey.
    video_latency_ms : float or None
        Mean capture-to-availability latency of the video, in place of the scenario's
        (its jitter and losses kept), as ``helipad eval --video-latency-ms``.
    """

    name = "sim"
    camera_id = "sim"

    def __init__(
        self,
        pad: PadSpec,
        scenario: str = DEFAULT_SCENARIO,
        seed: int = 0,
        *,
        fps: float = 30.0,
        camera: CameraIntrinsics = BEBOP2,
        color: bool = False,
        video_latency_ms: float | None = None,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        epoch_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        if not 1 <= fps <= 120:
            raise ValueError(f"fps: must be in [1, 120], got {fps}")
        if video_latency_ms is not None and not 0 <= video_latency_ms <= 2000:
            raise ValueError(f"video_latency_ms: must be in [0, 2000], got {video_latency_ms}")
        self.pad = pad
        self.camera = camera
        self.color = color
        self._monotonic_ns = monotonic_ns
        self._epoch_ns = epoch_ns
        self.setup = sample_trial(get_scenario(scenario), seed, pad, camera)
        self.codec: VideoCodec | None = None
        if video_latency_ms is not None:
            video = replace(self.setup.video, latency_s=video_latency_ms / 1e3)
            self.setup = replace(self.setup, video=video)
        self.frame_period_s = 1.0 / fps
        self.frames_rendered = 0
        self.frames_skipped = 0
        #: Frames the video link lost, and commands the command link lost.
        self.frames_lost = 0
        self.pcmds_lost = 0
        #: Delivered frames the decoder made nothing of (never published).
        self.frames_undecodable = 0
        #: Wall milliseconds each of the last ``RENDER_SAMPLES`` renders took.
        self.render_ms: collections.deque[float] = collections.deque(maxlen=RENDER_SAMPLES)
        self._world: World | None = None
        self._anchor_ns = 0
        self._mono0_ns = 0
        self._next_frame_s = 0.0
        self._frame_seq = 0
        self._alt_seq = 0

    # -- Backend ----------------------------------------------------------------------

    def start(self) -> None:
        st = self.setup.start
        drone_params = replace(
            DroneParams(), takeoff_altitude_m=float(st.z_m), takeoff_speed_mps=TAKEOFF_SPEED_MPS
        )
        gear = drone_params.gear_height_m
        state = DroneState(
            np.array([st.x_m, st.y_m, gear]), yaw_rad=float(st.yaw_rad), flying_state="landed"
        )
        self._world = World(
            state,
            self.setup.pad,
            self.setup.wind,
            np.random.default_rng([self.setup.seed, 0x3D]),
            drone_params=drone_params,
        )
        pad0 = self.setup.pad.start
        self._background = make_background(
            self.camera,
            np.random.default_rng(self.setup.background_seed),
            keep_clear=((pad0.x_m, pad0.y_m, 1.5 * self.pad.ring_outer_radius_m),),
        )
        self._frame_rng = np.random.default_rng([self.setup.seed, self.setup.frame_seed])
        self._altimeter = AltitudeSensor(
            np.random.default_rng([self.setup.seed, 0xA1]), self.setup.altitude
        )
        self._speedo = SpeedSensor(np.random.default_rng([self.setup.seed, 0x5E]))
        self._anchor_ns = self._epoch_ns()
        self._mono0_ns = self._monotonic_ns()
        self._next_frame_s = 0.0
        self._pcmd_at_s: float | None = None  # world time of the last fresh PCMD
        self.stale_pcmd_hovers = 0
        seed = self.setup.seed
        self._video = VideoLink(self.setup.video, np.random.default_rng([seed, 0x71]))
        if self.setup.video_bitrate_kbps:
            self.codec = VideoCodec(
                self.camera.width_px,
                self.camera.height_px,
                max_bitrate_bps=self.setup.video_bitrate_kbps * 1000,
                color=self.color,
            )
        self._command_link = VideoLink(self.setup.command_link, np.random.default_rng([seed, 0xC0]))
        # Rendered frames on their way to the bridge, and commands on their way to the
        # drone: (availability in ns since start, item), in availability order.
        self._in_flight: collections.deque[tuple[int, Frame]] = collections.deque()
        self._commands: collections.deque[tuple[int, Pcmd]] = collections.deque()

    def stop(self) -> None:
        self._world = None

    def clock_ns(self) -> int:
        return self._anchor_ns + (self._monotonic_ns() - self._mono0_ns)

    def sim_time_s(self) -> float:
        """Seconds of world time so far."""
        return 0.0 if self._world is None else self._world.t_s

    def next_frame_in_s(self) -> float:
        """Wall seconds until the next frame is due or reaches the bridge (<= 0: now)."""
        now_s = (self._monotonic_ns() - self._mono0_ns) * 1e-9
        next_s = self._next_frame_s
        if self._in_flight:
            next_s = min(next_s, self._in_flight[0][0] * 1e-9)
        return next_s - now_s

    def poll(self) -> Telemetry:
        world = self._require_world()
        now_s = (self._monotonic_ns() - self._mono0_ns) * 1e-9
        out = Telemetry(connected=True)
        due: list[tuple[float, Truth]] = []
        while self._next_frame_s <= now_s + DUE_TOLERANCE_S:
            self._advance_to(self._next_frame_s)
            t_ns = self._anchor_ns + round(self._next_frame_s * 1e9)
            self._sense(t_ns, out)
            due.append((self._next_frame_s, world.truth()))
            self._next_frame_s += self.frame_period_s
        self._advance_to(now_s)
        # Each captured frame crosses the video link; of those it delivers, only the newest
        # due instant is rendered (older ones are already late).
        delivered = []
        for due_s, truth in due:
            avail_ns = self._video.deliver(round(due_s * 1e9))
            if avail_ns is None:
                self.frames_lost += 1
            else:
                delivered.append((avail_ns, due_s, truth))
        if delivered:
            self.frames_skipped += len(delivered) - 1
            avail_ns, due_s, truth = delivered[-1]
            frame = self._capture(self._anchor_ns + round(due_s * 1e9), truth)
            done_ns = self._monotonic_ns() - self._mono0_ns  # not available before decoded
            if frame is not None:
                self._in_flight.append((max(avail_ns, done_ns), frame))
                out.truth.append(self._truth_msg(frame, truth))
        if self.codec is not None and due and (not delivered or delivered[-1][1] < due[-1][0]):
            # The newest frame was lost after the encoder: it is encoded, never decoded.
            due_s, truth = due[-1]
            self.codec.send(self._render_image(truth), delivered=False)
        arrived_ns = self._monotonic_ns() - self._mono0_ns
        while self._in_flight and self._in_flight[0][0] <= arrived_ns:
            out.frames.append(self._in_flight.popleft()[1])
        drone = world.drone.state
        out.flying_state = drone.flying_state
        out.battery_pct = max(0.0, 100.0 - 0.05 * world.t_s)
        return out

    def send_pcmd(self, pcmd: Pcmd) -> None:
        """Send ``pcmd`` over the command link: flown from its arrival (if it arrives)."""
        self._require_world()
        sent_ns = self._monotonic_ns() - self._mono0_ns
        arrive_ns = self._command_link.deliver(sent_ns)
        if arrive_ns is None:
            self.pcmds_lost += 1
        elif self.setup.command_link.ideal:  # at once, at the world's time
            self._apply(pcmd)
        else:
            self._commands.append((arrive_ns, pcmd))

    def takeoff(self) -> None:
        self._require_world().drone.takeoff()

    def land(self) -> None:
        self._require_world().drone.land()

    def emergency(self) -> None:
        # The simulated drone has no motors to cut: it is put down where it is, at once
        # (a real Bebop falls; nothing here models the fall or the damage).
        world = self._require_world()
        drone = world.drone
        if drone.state.flying_state == "landed":
            return
        drone.state.position_m[2] = drone.params.gear_height_m
        drone.state.velocity_mps = np.zeros(3)  # or a climb in progress lifts it again
        drone.land()
        drone.step(1e-3)

    # -- internals ---------------------------------------------------------------------

    def _require_world(self) -> World:
        if self._world is None:
            raise RuntimeError("the sim backend is not started")
        return self._world

    def _apply(self, pcmd: Pcmd) -> None:
        world = self._require_world()
        world.drone.command(pcmd)
        self._pcmd_at_s = world.t_s if pcmd.flag == 1 else None

    def _advance_to(self, t_s: float) -> None:
        world = self._require_world()
        dt = 1.0 / PHYSICS_HZ
        while world.t_s + dt <= t_s + 1e-12:
            while self._commands and self._commands[0][0] <= round(world.t_s * 1e9):
                self._apply(self._commands.popleft()[1])
            if self._pcmd_at_s is not None and world.t_s - self._pcmd_at_s > PCMD_MAX_AGE_S:
                world.drone.command(HOVER)  # the bridge went quiet: hover (see PCMD_MAX_AGE_S)
                self._pcmd_at_s = None
                self.stale_pcmd_hovers += 1
            world.advance(dt)

    def _sense(self, stamp_ns: int, out: Telemetry) -> None:
        world = self._require_world()
        z = self._altimeter.read(stamp_ns, float(world.drone.state.position_m[2]))
        if z is not None:
            out.altitudes.append(AltitudeReading(self._alt_seq, stamp_ns, z, "sim"))
            self._alt_seq += 1
        speed = self._speedo.read(stamp_ns, world.drone.velocity_body_xy())
        if speed is not None:
            out.speed_body_mps = speed

    def _capture(self, stamp_ns: int, truth: Truth) -> Frame | None:
        """The frame of the world as ``truth`` has it, stamped ``stamp_ns`` (its capture),
        through the codec if any; None if the decoder made nothing of it."""
        image = self._render_image(truth)
        if self.codec is not None:
            decoded = self.codec.send(image, delivered=True)
            if decoded is None:
                self.frames_undecodable += 1
                return None
            image = decoded
        seq = self._frame_seq
        self._frame_seq += 1
        return Frame(seq, stamp_ns, image)

    def _render_image(self, truth: Truth) -> NDArray[np.uint8]:
        start_ns = self._monotonic_ns()
        result = render_view(
            self.pad,
            self.camera,
            truth.camera,
            truth.pad,
            self._frame_rng,
            self.setup.conditions,
            background=self._background,
            color=self.color,
        )
        self.render_ms.append((self._monotonic_ns() - start_ns) * 1e-6)
        self.frames_rendered += 1
        return result.image

    def _truth_msg(self, frame: Frame, truth: Truth) -> SimTruth:
        st = self._require_world().drone.state
        v = truth.drone_velocity_mps
        return SimTruth(
            stamp_ns=frame.stamp_ns,
            seq=frame.seq,
            drone_x_m=truth.drone.x_m,
            drone_y_m=truth.drone.y_m,
            drone_z_m=truth.drone.z_m,
            drone_roll_rad=st.roll_rad,
            drone_pitch_rad=st.pitch_rad,
            drone_yaw_rad=truth.drone.yaw_rad,  # the centre, not the nose camera, lands
            drone_vx_mps=float(v[0]),
            drone_vy_mps=float(v[1]),
            drone_vz_mps=float(v[2]),
            pad_x_m=truth.pad.x_m,
            pad_y_m=truth.pad.y_m,
            pad_yaw_rad=truth.pad.yaw_rad,
        )
