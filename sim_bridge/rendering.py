"""The camera: a render thread that turns the physics' state into images and CameraInfo.

The render thread owns the GL context and renders a copy of the state handed over by the
physics loop (:meth:`FrameRenderer.request`), with the exposure's motion blur, the lens and
sensor of the camera model, occlusions and the fault window; each frame is stamped with
the sim time of the rendered state and published with its ground truth, or later (the
plant's frame latency, the fault's latency: :meth:`FrameRenderer.publish_due`).
"""

import queue
import struct
import threading
import time
from typing import NamedTuple

import numpy as np

import rclpy
from sensor_msgs.msg import CameraInfo

from clhbvs_ros.core.board import hidden_tags
from clhbvs_ros.nodes.stamps import seconds_stamp


class FrameFaults(NamedTuple):
    """The fault injection window and what it does to frames (parameters fault_*)."""

    start_s: float          # window start [s sim time] (< 0: no faults)
    duration_s: float       # window length [s]
    occlude: bool           # black images (tag occluded)
    drop_fraction: float    # this fraction of frames is not published
    latency_s: float        # images published this long after capture [s sim time]


class FrameRenderer:
    """The render thread, its hand-over of states and the frames it published.

    ``occlusions`` (core.board.Occlusion) and ``tag_geoms`` ({tag id: geom}) hide tags on
    a schedule; ``faults``: :class:`FrameFaults`; ``lock``: the bridge's lock of the
    physics, under which the delayed frames are queued; ``running()``: False once the node
    stops. Read by the diagnostics: ``frames``, ``render_ms`` (render time per frame [ms]).
    """

    def __init__(self, logger, phys, scenario, camera, plant, occlusions, tag_geoms, faults,
                 image_encoding, camera_frame, pub_img, pub_info, ground_truth, lock, running):
        self.logger = logger
        self.phys = phys
        self.scenario = scenario
        self.camera = camera
        self.plant = plant
        self.plant_rng = np.random.default_rng([0, 1919])    # frame latency jitter
        self.occlusions = occlusions
        self.tag_geoms = tag_geoms
        self.faults = faults
        self.image_encoding = image_encoding
        self.camera_frame = camera_frame
        self.pub_img = pub_img
        self.pub_info = pub_info
        self.ground_truth = ground_truth
        self.lock = lock
        self.running = running
        self.camera_ready = threading.Event()
        self.camera_error = None             # why the renderer could not be created
        self.camera_fatal = False
        self.stopping = False
        self.render_queue = queue.Queue(maxsize=1)
        self.delayed = []             # (publish time, image, info, capture time): latency
        self.render_done = threading.Event()
        self.last_frame = None        # (image, CameraInfo (serialized), t) last published
        self._info_template = None
        self.frames_repeated = 0
        self.render_done.set()
        self.frames = 0
        self.render_ms = []
        self.thread = threading.Thread(target=self._render_loop, name="render", daemon=True)

    # -- the physics loop's side ----------------------------------------------------------
    def start(self):
        """Start the render thread and wait until its renderer is made (or not).

        Return False when ``running()`` turned False first (the thread is then stopped).
        """
        self.thread.start()
        while not self.camera_ready.wait(0.1):
            if not self.running():
                self.stop()
                return False
        return True

    def stop(self):
        """End the render thread (waits up to 2 s for it)."""
        self.stopping = True
        self.thread.join(timeout=2.0)

    def request(self, exposure, t, wait):
        """Hand a frame over: the configurations ``exposure`` (qpos, the last at ``t`` [s]).

        ``wait`` (lockstep): the image is out before the caller steps; else (realtime)
        never stall physics: a frame is dropped while the last one is still rendering.
        """
        if self.camera_error is not None:        # no camera: never wait for a frame
            return
        if wait:
            if not self.wait_rendered():
                return
            self.render_done.clear()
            self.render_queue.put((exposure, t))
            self.wait_rendered()                 # lockstep: the image is out before we step
        else:
            try:                                 # realtime: never stall physics
                self.render_done.clear()
                self.render_queue.put_nowait((exposure, t))
            except queue.Full:
                pass

    def wait_rendered(self):
        """Wait until the frame handed over is done; False once ``running()`` is False."""
        while not self.render_done.wait(timeout=0.1):
            if not self.running():
                return False
        return True

    def publish_due(self, t):
        """Publish the delayed frames due by sim time ``t`` [s] (lock held)."""
        while self.delayed and self.delayed[0][0] <= t + 1e-9:
            _, img_msg, info_msg, t_capture = self.delayed.pop(0)
            self._publish(img_msg, info_msg, t_capture)

    def repeat_last_frame(self, repeat_s):
        """Lockstep, no command for lockstep_frame_repeat_s: publish the last frame again.

        A frame published while a link of the vision pipeline (image -> feature_node ->
        homography_node -> controller) was still being matched in discovery never arrives
        (reliable, volatile): the controller, which waits for the measurement of every
        announced frame, would give it up only after its vision_wait_timeout_s and the run
        would differ from the others. The same image with the same stamp changes nothing
        downstream: the vision nodes are stateless per frame and the controller drops a
        measurement of a frame it has. ``repeat_s``: lockstep_frame_repeat_s [s], said.
        """
        frame = self.last_frame
        if frame is None:
            return
        img, info, t = frame
        self.pub_img.publish(img)
        self.pub_info.publish(info)
        self.frames_repeated += 1
        if self.frames_repeated <= 3:
            self.logger.info(f"lockstep: no command for lockstep_frame_repeat_s = "
                             f"{repeat_s} s: the frame of t = {t:.3f} s published again")

    # -- the frames ---------------------------------------------------------------------------
    def _publish(self, img_msg, info_msg, t):
        """Publish a frame (serialized image and CameraInfo) captured at ``t`` [s]."""
        self.pub_img.publish(img_msg)
        self.pub_info.publish(info_msg)
        self.last_frame = (img_msg, info_msg, t)

    def _info_bytes(self, stamp):
        """Return a frame's serialized CameraInfo: the template with the stamp written in."""
        if self._info_template is None:
            from rclpy.serialization import serialize_message
            template = bytearray(serialize_message(self._camera_info(seconds_stamp(0.0))))
            assert template[:2] == b"\x00\x01"   # little-endian; the stamp at bytes 4..11
            self._info_template = bytes(template)
        out = bytearray(self._info_template)
        struct.pack_into("<iI", out, 4, stamp.sec, stamp.nanosec)
        return bytes(out)

    def _camera_info(self, stamp):
        """Return the scenario camera's CameraInfo: K [px], the lens's distortion (plumb_bob)."""
        K = self.scenario.K
        W, H = self.scenario.image_size
        info = CameraInfo()
        info.header.stamp = stamp
        info.header.frame_id = self.camera_frame
        info.width, info.height = W, H
        info.distortion_model = "plumb_bob"
        info.d = self.camera.distortion.tolist()       # k1 k2 p1 p2 k3 of the lens
        info.k = K.ravel().tolist()
        info.r = np.eye(3).ravel().tolist()
        info.p = np.hstack([K, np.zeros((3, 1))]).ravel().tolist()
        return info

    def _render_loop(self):
        """Render thread: owns the GL context and a copy of the state."""
        from .physics import CameraRenderer
        W, H = self.scenario.image_size
        cam = None
        try:
            # a small image first: when it works and the scenario's size does not, the
            # size is the problem (a failed context can leave GL unusable for a retry)
            CameraRenderer(self.phys.model, 64, 48).close()
            try:
                cam = CameraRenderer(self.phys.model, W, H)
            except Exception as exc:
                self.camera_fatal = True
                self.camera_error = (f"scenario camera.image_size = [{W}, {H}]: the renderer "
                                     f"cannot allocate an image this large "
                                     f"({type(exc).__name__}: {exc})").splitlines()[0]
        except Exception as exc:               # no EGL: say so once, keep physics running
            self.camera_error = f"{type(exc).__name__}: {exc}".splitlines()[0]
            self.logger.error(f"camera disabled: cannot create the renderer "
                              f"({self.camera_error}); set MUJOCO_GL=egl and "
                              f"install libegl1")
        self.camera_ready.set()
        if cam is None:
            return
        faults = self.faults
        f_start = faults.start_s
        f_end = f_start + faults.duration_s
        drop = float(faults.drop_fraction)
        mono = self.image_encoding == "mono8"
        # each frame goes out as serialized bytes built from the pixels (one copy; rclpy's
        # message object costs 8.6 ms per 640x480 rgb8 frame), its CameraInfo as a
        # serialized template with the stamp written in
        from clhbvs_ros.lib.cdr import ImageSerializer
        from .physics import grey
        lens_and_sensor = self.camera.image_pipeline(self.scenario.K, (W, H))
        image_cdr = ImageSerializer(self.camera_frame, H, W, self.image_encoding,
                                    W * (1 if mono else 3))
        n_frame = 0
        while not self.stopping:
            try:
                exposure, t = self.render_queue.get(timeout=0.1)
            except queue.Empty:
                continue
            t0 = time.perf_counter()
            fault = f_start >= 0 and f_start <= t < f_end
            qpos = exposure[-1]
            hidden = [self.tag_geoms[g] for g in hidden_tags(self.occlusions, t)]
            img = cam.render(qpos, occlude=fault and faults.occlude, hidden=hidden)
            if len(exposure) > 1:                 # motion blur: mean over the exposure
                acc = img.astype(np.float32)
                for q_sub in exposure[:-1]:
                    acc += cam.render(q_sub, occlude=fault and faults.occlude, hidden=hidden)
                img = (acc / len(exposure)).round().astype(np.uint8)
            n_frame += 1
            dropped = fault and int(n_frame * drop) > int((n_frame - 1) * drop)
            if mono:
                img = grey(img)
            img = lens_and_sensor(img)            # distortion (remap), sensor noise
            stamp = seconds_stamp(t)
            latency = self.plant.frame_latency(self.plant_rng)   # capture to delivery
            msg = image_cdr.serialize(stamp.sec, stamp.nanosec, np.ascontiguousarray(img))
            info = self._info_bytes(stamp)
            try:
                self.ground_truth.publish(qpos, stamp)
                if dropped:
                    pass                          # fault: this frame never leaves the camera
                elif (fault and faults.latency_s > 0) or latency > 0:
                    late = latency + (faults.latency_s if fault else 0.0)
                    with self.lock:               # published by the physics loop, later
                        j = len(self.delayed)
                        while j and self.delayed[j - 1][0] > t + late:
                            j -= 1                # delivery order (jitter)
                        self.delayed.insert(j, (t + late, msg, info, t))
                else:
                    self._publish(msg, info, t)
            except Exception:
                if rclpy.ok():
                    raise
                break                             # shutting down
            self.render_ms.append((time.perf_counter() - t0) * 1e3)
            self.frames += 1
            self.render_done.set()
        cam.close()
