"""See a policy drive: one episode rendered with highway-env's offscreen renderer into an animated GIF.

Every simulation frame is kept (5 per second on highway-fast-v0), so the GIF
plays in real time; a caption line names the policy, step, speed, lane and return.

    frames = record_episode(cfg, policy, seed=10_000, path="drive.gif")
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lanebus.common.config import RunConfig
from lanebus.common.envs.factory import make_env

__all__ = ["record_episode", "VIDEO_SUFFIXES"]

VIDEO_SUFFIXES = (".gif",)


class _FrameHook:
    """Stands where highway-env expects a RecordVideo wrapper: it captures the frames between decisions."""

    def __init__(self, env):
        self.env, self.frames = env, []

    def _capture_frame(self) -> None:
        self.frames.append(self.env.render())


def record_episode(cfg: RunConfig, make_policy, seed: int, path: str | Path, name: str = "policy") -> dict:
    """Play one episode reset with ``seed`` and write it to ``path``; ``make_policy(env)`` builds the policy."""
    from PIL import Image, ImageDraw

    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"video {str(path)!r}: the file name must end in one of {list(VIDEO_SUFFIXES)}")
    env = make_env(cfg.env, render_mode="rgb_array")
    policy = make_policy(env)
    hook = _FrameHook(env)
    env.unwrapped._record_video_wrapper = hook
    obs, _ = env.reset(seed=seed)
    captions, total, done, step, info = [], 0.0, False, 0, {}
    hook.frames.append(env.render())
    captions.append(f"{name}  seed {seed}")
    while not done:
        action, _ = policy.select_action(np.asarray(obs, dtype=np.float32))
        obs, reward, terminated, truncated, info = env.step(action)
        hook.frames.append(env.render())
        total += float(reward)
        step += 1
        done = terminated or truncated
        label = env.unwrapped.action_type.actions.get(int(action), str(action)) \
            if hasattr(env.unwrapped, "action_type") else str(action)
        caption = (f"{name}  t={step:>2}s  {label:<12} v={info.get('speed', 0):4.1f} m/s  lane {info.get('lane', '-')}"
                   f"  return {total:6.2f}" + ("  CRASH" if info.get("crashed") else ""))
        captions.extend([caption] * (len(hook.frames) - len(captions)))
    env.close()
    images = []
    for frame, caption in zip(hook.frames, captions):
        img = Image.fromarray(np.asarray(frame, dtype=np.uint8))
        ImageDraw.Draw(img).text((8, 4), caption, fill=(255, 255, 255))
        images.append(img.convert("P", palette=Image.Palette.ADAPTIVE))
    frame_ms = int(1000 / env.unwrapped.config.get("simulation_frequency", 5)) if hasattr(env.unwrapped, "config") \
        else 50
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=frame_ms, loop=0)
    return {"video": str(path), "frames": len(images), "return": total, "steps": step,
            "crashed": bool(info.get("crashed", False))}
