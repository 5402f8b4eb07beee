"""Benchmark: what the drummer's body costs per frame, the human (skinning + upload) against the mannequin
(rigid pieces + upload), side by side in one process.

    pose   = Poser.pose: every moving mesh's world vertices and normals (the human: dual quaternion
             skinning of the whole body, then its regions; the mannequin: one rigid transform per piece)
    upload = SceneUpdater.apply: the vertices written through mi.traverse and params.update() (which
             rebuilds the acceleration structure, whatever changed)

over ``--frames`` frames of the demo (24 fps from 2 s), interleaved frame by frame (human, mannequin), best
of ``--rounds``; the human's skinning alone (HumanBody.pose) is timed too. Prints ms per frame and the
ratios human / mannequin.

    .venv/bin/python bench/body.py                   # 48 frames, 3 rounds, the draft preset (~1 min)
    .venv/bin/python bench/body.py --config preview --frames 96
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mvrender.pipeline import config_of, demo_request, read_song, scene_plan  # noqa: E402


def loaded(song, cfg, motion, body: str):
    """A LoadedScene of the song with the profile's body replaced by ``body``."""
    from mvrender.scene.view import LoadedScene, Staging

    plan = scene_plan(song, cfg, motion.events)
    plan = dataclasses.replace(plan, body=plan.body.model_copy(update={"model": body}))
    staging = Staging(plan)
    track = staging.camera(motion.frame_times, motion.frame_times, motion)
    return LoadedScene(plan, staging, motion, track), track


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--config", default="draft")
    args = ap.parse_args(argv)

    import drjit as dr

    from mvrender.variant import choose_variant

    choose_variant()
    req = demo_request(config=args.config)
    song, cfg = read_song(req), config_of(req)
    times = 2.0 + np.arange(args.frames) / cfg.render.fps
    motion = song.motion(times)
    scenes = {body: loaded(song, cfg, motion, body) for body in ("human", "mannequin")}
    best = {(body, what): np.inf for body in scenes for what in ("pose", "upload", "skin")}
    for _ in range(args.rounds):
        spent = {key: 0.0 for key in best}
        for j in range(args.frames):
            for body, (scene, track) in scenes.items():
                t0 = time.perf_counter()
                posed = scene.poser.pose(motion, j)
                t1 = time.perf_counter()
                scene.updater.apply(posed, track.to_world[j], track.fov[j])
                dr.sync_thread()
                t2 = time.perf_counter()
                spent[(body, "pose")] += t1 - t0
                spent[(body, "upload")] += t2 - t1
                if body == "human":
                    skinned = next(iter(scene.parts.skinned.values())).body
                    t3 = time.perf_counter()
                    skinned.pose(motion.joint_world[j])
                    spent[(body, "skin")] += time.perf_counter() - t3
        best = {key: min(best[key], spent[key]) for key in best}
    ms = {key: 1000.0 * value / args.frames for key, value in best.items()}
    tris = {body: scene.parts.triangle_count for body, (scene, _) in scenes.items()}
    print(f"{args.frames} frames of the demo, {args.config} preset, best of {args.rounds} (ms per frame)")
    print(f"{'':12s}{'pose':>9s}{'upload':>9s}{'total':>9s}   triangles in the scene")
    for body in scenes:
        total = ms[(body, "pose")] + ms[(body, "upload")]
        print(f"{body:12s}{ms[(body, 'pose')]:9.2f}{ms[(body, 'upload')]:9.2f}{total:9.2f}   {tris[body]}")
    human = ms[("human", "pose")] + ms[("human", "upload")]
    mannequin = ms[("mannequin", "pose")] + ms[("mannequin", "upload")]
    print(f"human skinning alone (HumanBody.pose): {ms[('human', 'skin')]:.2f} ms")
    ratio = {what: ms[("human", what)] / ms[("mannequin", what)] for what in ("pose", "upload")}
    print(f"ratio human / mannequin: pose {ratio['pose']:.2f}, upload {ratio['upload']:.2f}, "
          f"total {human / mannequin:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
