"""Filmstrips of episodes, rendered offscreen (EGL): the robot seen from the side it falls
across, a frame every `every` seconds from just before the push, one row per episode."""

import math

import mujoco
import numpy as np
from PIL import Image, ImageDraw

WIDTH, HEIGHT = 200, 160


class Filmstrip:
    def __init__(self, world, every=1.5, frames=9):
        self.world = world
        self.every, self.frames = every, frames
        self.renderer = mujoco.Renderer(world.model, HEIGHT, WIDTH)
        self.camera = mujoco.MjvCamera()
        self.rows = []  # (label, [images])
        self.current = None
        # The GL context and shaders made now, not in the middle of an episode.
        self.renderer.update_scene(world.data)
        self.renderer.render()

    def begin(self, label, push, lead=0.5):
        """A new row: frames from `lead` s before the push at `push`."""
        self.current = (label, [], push - lead)
        self.push = push

    def see(self, now, direction):
        """Renders a frame when one is due."""
        if self.current is None:
            return
        label, images, start = self.current
        if len(images) >= self.frames or now < start + len(images) * self.every:
            return
        w = self.world
        # Across the fall: front/back seen from the robot's side, left/right from its front.
        side = 90.0 if direction in ("front", "back") else 0.0
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = [w.data.xpos[w.torso][0], w.data.xpos[w.torso][1], 0.2]
        self.camera.distance = 1.1
        self.camera.elevation = -12.0
        self.camera.azimuth = math.degrees(w.heading()) + 180.0 + side
        self.renderer.update_scene(w.data, self.camera)
        images.append((now - self.push, self.renderer.render().copy()))

    def end(self, outcome):
        if self.current is not None:
            label, images, _ = self.current
            self.rows.append((f"{label}: {outcome}", images))
        self.current = None

    def save(self, path):
        if not self.rows:
            return
        cols = max(len(images) for _, images in self.rows)
        pad = 18
        out = Image.new("RGB", (cols * WIDTH, len(self.rows) * (HEIGHT + pad)), "white")
        draw = ImageDraw.Draw(out)
        for r, (label, images) in enumerate(self.rows):
            y = r * (HEIGHT + pad)
            draw.text((4, y + 3), label, fill="black")
            for c, (t, img) in enumerate(images):
                out.paste(Image.fromarray(np.asarray(img)), (c * WIDTH, y + pad))
                draw.text((c * WIDTH + 4, y + pad + 3), f"{t:+.1f} s", fill="white")
        out.save(path)
