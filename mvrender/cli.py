"""`mvrender …`: the user's interface. Bad input → one line on stderr, exit 2; no partial output."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from mvrender.errors import MvrenderError


def _frames_arg(text: str) -> tuple[int, int | None]:
    try:
        a, _, b = text.partition(":")
        start = int(a) if a else 0
        stop = int(b) if b else None
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A:B frame numbers, got {text!r}") from None
    if start < 0 or (stop is not None and stop <= start):
        raise argparse.ArgumentTypeError(f"expected 0 <= A < B, got {text!r}")
    return start, stop


def _common_midi(p: argparse.ArgumentParser, from_audio: bool = False) -> None:
    if from_audio:
        p.add_argument("midi", type=Path, nargs="?", default=None,
                       help="the drum part: a Standard MIDI File (none: transcribed from --audio)")
    else:
        p.add_argument("midi", type=Path, help="the drum part: a Standard MIDI File")
    p.add_argument("--kit", default="rock", help="kit name in kits/ or a kit .toml (default rock)")
    p.add_argument("--profile", default="default",
                   help="drummer profile in poses/ or a .toml (default default)")
    p.add_argument("--hands", default=None, choices=("simple", "pairwise", "optimal"),
                   help="limb assignment algorithm (default: the profile's, optimal)")
    p.add_argument("--drum-channel", default=None, metavar="N[,N…]",
                   help="1-based channel, or several merged into one part: 10,11 (default 10 and GS/XG drum "
                        "parts)")
    p.add_argument("--track", default=None, help="track name or 0-based index")
    p.add_argument("--sequence", type=int, default=None, help="SMF type 2: which sequence")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mvrender", description="Drum MIDI + audio → path-traced drummer video")
    ap.add_argument("--version", action="version", version=f"mvrender {__import__('mvrender').__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    for add in (_render_parser, _motion_parser, _check_parser, _still_parser, _compare_parser, _demo_parser,
                _poses_parser, _export_parser, _studio_parser, _transcribe_parser):
        add(sub)
    return ap


def _config_args(p: argparse.ArgumentParser, config_help: str) -> None:
    p.add_argument("--config", default="preview", help=config_help)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key, e.g. --set camera.fov=35 (repeatable)")


def _render_parser(sub) -> None:
    r = sub.add_parser("render", help="render the video of a drum part")
    _common_midi(r, from_audio=True)
    r.add_argument("--audio", type=Path, default=None,
                   help="the song's audio (WAV/FLAC/MP3/OGG/M4A); alone, without a MIDI file, its drums are "
                        "transcribed first (cached in the work dir)")
    r.add_argument("--no-audio", action="store_true", help="a silent video (default: synthesise the drums)")
    r.add_argument("--audio-offset", type=float, default=0.0, metavar="SECONDS",
                   help="shift the audio against the MIDI (positive: audio starts later)")
    _config_args(r, "render preset in configs/ or a .toml (default preview)")
    r.add_argument("-o", "--output", type=Path, default=None, help="output MP4 (default out/<song>.mp4)")
    r.add_argument("--frames", type=_frames_arg, default=None, metavar="A:B",
                   help="render frames A..B-1 only")
    _executor_args(r)
    r.add_argument("--work-dir", type=Path, default=None,
                   help="frames and manifest (default out/<name>.frames)")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--resume", dest="resume", action="store_true", default=True,
                   help="skip frames already rendered for the same inputs (the default)")
    g.add_argument("--no-resume", dest="resume", action="store_false",
                   help="render every frame again (the inputs must still match, or --force)")
    r.add_argument("--force", action="store_true",
                   help="overwrite an existing output; discard frames rendered from other inputs")
    r.add_argument("--quiet", action="store_true", help="no progress output (for logs)")


def _executor_args(r: argparse.ArgumentParser) -> None:
    r.add_argument("--executor", default="local", choices=("local", "ray"),
                   help="where frames render: worker processes here (default) or a Ray cluster")
    r.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local: render processes (default 2 on a multi-core machine when 48+ frames are to "
                        "render, else 1); ray: actors (default: as many as the cluster's CPUs allow)")
    r.add_argument("--threads", type=int, default=None, metavar="N",
                   help="local: render threads per worker (default: the cores split among the workers)")
    r.add_argument("--address", default=None, metavar="ADDR",
                   help="ray: auto (the cluster started here by `ray start`), ray://host:10001 (Ray Client) "
                        "or host:6379; default: start a Ray instance on this machine (127.0.0.1 only)")
    r.add_argument("--ray-cpus-per-actor", type=float, default=2.0, metavar="N",
                   help="ray: CPUs (and render threads) per actor (default 2)")
    r.add_argument("--ray-gpus-per-actor", type=float, default=0.0, metavar="N",
                   help="ray: GPUs per actor, for the cuda variant (fractions share a GPU; default 0)")


def _motion_parser(sub) -> None:
    m = sub.add_parser("motion", help="the animation stage only: write the Motion .npz")
    _common_midi(m)
    g = m.add_mutually_exclusive_group()
    g.add_argument("--fps", type=float, default=60.0)
    g.add_argument("--times", type=Path, default=None, help="sample at these seconds (one per line)")
    m.add_argument("-o", "--output", type=Path, required=True)


def _check_parser(sub) -> None:
    c = sub.add_parser("check", help="what was read: events per type and limb, dropped notes, warnings")
    _common_midi(c, from_audio=True)
    c.add_argument("--audio", type=Path, default=None,
                   help="without a MIDI file: check the drums transcribed from this audio (the ones a "
                        "default `render --audio` cached, else transcribed now and not kept)")
    c.add_argument("--json", action="store_true", help="machine-readable output")
    c.add_argument("--cuts", action="store_true", help="print the auto-director's cut list for --config")
    _config_args(c, "render preset whose [camera.director] plans the cuts")


def _still_parser(sub) -> None:
    s = sub.add_parser("still", help="render one frame, for config tweaks")
    _common_midi(s)
    s.add_argument("--time", type=float, required=True, help="seconds into the song")
    _config_args(s, "render preset in configs/ or a .toml (default preview)")
    s.add_argument("-o", "--output", type=Path, required=True,
                   help=".png (tonemapped sRGB) or .exr (linear, for `mvrender compare`)")
    s.add_argument("--json", action="store_true",
                   help="also print what the frame shows as JSON: the camera, the image boxes of head, "
                        "hands and kit, head_visible")


def _export_parser(sub) -> None:
    e = sub.add_parser("export", help="the performance as glTF (.glb/.gltf), BVH or USD, for Blender & co.")
    _common_midi(e)
    e.add_argument("-o", "--output", type=Path, required=True,
                   help=".glb/.gltf (scene + animation), .bvh (skeleton only), .usd/.usda/.usdc")
    e.add_argument("--fps", type=float, default=60.0, help="frames per second of the animation (default 60)")
    _config_args(e, "render preset whose camera, stage and detail are exported (default preview)")
    e.add_argument("--audio", type=Path, default=None,
                   help="the song's audio, copied beside the export (default: the synthesised drums, .wav)")
    e.add_argument("--no-audio", action="store_true", help="write no audio beside the export")


def _transcribe_parser(sub) -> None:
    t = sub.add_parser("transcribe", help="the drums of a song's audio as a General MIDI drum part with its "
                                          "tempo map")
    t.add_argument("audio", type=Path, help="the song (WAV/FLAC/MP3/OGG/M4A, anything ffmpeg decodes)")
    t.add_argument("-o", "--output", type=Path, default=None, help="the MIDI file (default out/<song>.mid)")
    t.add_argument("--quiet", action="store_true", help="no progress output")


def _compare_parser(sub) -> None:
    cp = sub.add_parser("compare", help="regression metrics (relative MSE, SSIM) of a render against a "
                                        "reference + a false-colour diff image")
    cp.add_argument("a", type=Path, help="the new render (.exr or .png)")
    cp.add_argument("b", type=Path, help="the reference")
    cp.add_argument("--diff", type=Path, default=None, help="write a false-colour difference image (.png)")
    cp.add_argument("--metric", choices=("relmse", "dssim"), default="relmse",
                    help="what --tolerance bounds: relmse (linear relative MSE, the default)"
                         " or dssim (1 - SSIM)")
    cp.add_argument("--tolerance", type=float, default=None,
                    help="exit 1 when the metric exceeds this (e.g. 2e-3 for relmse)")


def _demo_parser(sub) -> None:
    d = sub.add_parser("demo", help="render the bundled demo song to out/demo.mp4")
    d.add_argument("--config", default="preview")
    d.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    d.add_argument("-o", "--output", type=Path, default=Path("out/demo.mp4"))
    d.add_argument("--force", action="store_true", default=True, help=argparse.SUPPRESS)
    d.add_argument("--quiet", action="store_true")


def _poses_parser(sub) -> None:
    p = sub.add_parser("poses", help="the pose library")
    psub = p.add_subparsers(dest="poses_command", required=True)
    ps = psub.add_parser("solve", help="solve UP/DOWN poses by IK → poses/<kit>.<profile>.toml")
    ps.add_argument("--kit", default="rock")
    ps.add_argument("--profile", default="default")


def _studio_parser(sub) -> None:
    s = sub.add_parser("studio", help="a local web page: play the song live, set camera, lights and poses")
    _common_midi(s)
    s.add_argument("--audio", type=Path, default=None,
                   help="the song's audio (default: the drum synthesiser plays the part)")
    _config_args(s, "render preset the page starts from, in configs/ or a .toml (default preview)")
    s.add_argument("--port", type=int, default=8765, help="TCP port (default 8765; 0: any free one)")
    s.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    s.add_argument("--save-dir", type=Path, default=None,
                   help="where Save writes configs/ and scenes/ (default: the working directory)")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    warnings.simplefilter("default", RuntimeWarning)
    warnings.formatwarning = lambda msg, *a, **k: f"warning: {msg}\n"
    try:
        return COMMANDS[args.command](args)
    except MvrenderError as exc:
        print(f"mvrender: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("mvrender: interrupted; finished frames are kept, run the same command to resume",
              file=sys.stderr)
        return 130


def request(args):
    """The parsed command line as a pipeline Request."""
    from mvrender.pipeline import ExecutorOptions, Request

    kw = dict(vars(args))
    if "executor" in kw:
        kw["executor"] = ExecutorOptions(kind=args.executor, workers=args.workers, threads=args.threads,
                                         address=args.address, ray_cpus_per_actor=args.ray_cpus_per_actor,
                                         ray_gpus_per_actor=args.ray_gpus_per_actor)
    return Request.of(**kw)


def cmd_motion(args) -> int:
    from mvrender import pipeline

    pipeline.check_motion_args(args.fps, args.times, args.output)
    song = pipeline.read_song(request(args))
    times = pipeline.motion_times(args.times, song.duration_s, args.fps)
    motion = song.motion(times)
    motion.save(args.output)
    print(f"{args.output}: {len(times)} samples, {len(motion.joint_names)} joints,"
          f" {len(motion.part_names)} parts, {len(motion.site_names)} sites, {len(motion.events)} events")
    return 0


def cmd_check(args) -> int:
    from mvrender import pipeline

    if args.midi is not None:
        if args.audio is not None:
            raise MvrenderError("check reads a MIDI file or, without one, the drums transcribed from "
                                "--audio; not both", field="--audio")
        return _check(args)
    with pipeline.transcription_for_check(args.audio) as done:
        how = "transcribed earlier" if done.cached else "transcribed now"
        print(f"{args.audio}: no MIDI file given; checking the drums {how} ({done.midi})")
        args.midi = done.midi
        return _check(args)


def _check(args) -> int:
    from mvrender import pipeline

    warnings.simplefilter("ignore", RuntimeWarning)  # the report lists them
    song = pipeline.read_song(request(args))
    if args.cuts:
        return _print_cuts(args, song)
    rep = pipeline.check_report(song)
    if args.json:
        print(json.dumps(rep, indent=1))
        return 0
    print(f"{rep['file']}: {rep['duration_s']} s, kit {rep['kit']}, channel {rep['drum_channel']},"
          f" note map {rep['note_map']}")
    print(f"tempo: {rep['tempo_changes']} change(s), starting at {rep['first_bpm']} bpm;"
          f" meter {', '.join(rep['time_signatures'])}")
    print(f"events: {rep['events_read']} read, {rep['events_played']} played,"
          f" {len(rep['dropped'])} dropped, {rep['doubles_removed']} doubles removed")
    print("per type: " + ", ".join(f"{k} {v}" for k, v in rep["per_type"].items()))
    print("per limb: " + ", ".join(f"{k} {v}" for k, v in rep["per_limb"].items()))
    for d in rep["dropped"]:
        print(f"dropped: {d['reason']}")
    if rep["unmapped_notes"]:
        print("unmapped notes: " + ", ".join(f"{k}×{v}" for k, v in rep["unmapped_notes"].items()))
    for w in rep["warnings"]:
        print(f"warning: {w}")
    return 0


def cmd_render(args) -> int:
    import signal

    from mvrender import pipeline

    def _stop(signum, frame):  # SIGTERM (a scheduler, `kill`) stops like Ctrl-C: workers end, frames stay
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _stop)
    try:
        req = request(args)
        if req.midi is None:
            req, done = pipeline.transcribed_request(req)
            if done.cached:
                print(f"{req.audio}: no MIDI file given; using the drums transcribed earlier ({done.midi})")
            else:
                print(f"{req.audio}: no MIDI file given; transcribed the drums: {_part_summary(done.part)}"
                      f" → {done.midi}")
        pipeline.render(req)
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


def _print_cuts(args, song) -> int:
    """`check --cuts`: the director's shot list (what camera.rig = "auto" renders)."""
    from mvrender import pipeline
    from mvrender.scene.director import format_cuts

    cfg = pipeline.load_config(args.config, args.overrides)
    grid = song.grid
    shots = pipeline.shot_list(song, cfg)
    d = cfg.camera.director
    if args.json:
        rows = []
        for s in shots:
            bar, beat = grid.bar_beat(s.start_s)
            rows.append({"start_s": round(s.start_s, 4), "bar": bar, "beat": round(beat, 3), "rig": s.rig,
                         "why": s.reason})
        print(json.dumps(rows, indent=1))
        return 0
    print(f"{song.reading.midi.path}: {len(shots)} shots, {len(shots) - 1} cuts over {song.duration_s:.2f} s"
          f" (phrase {d.phrase_bars} bars, cuts at least {d.min_shot_bars:g} bar apart;"
          f" rigs {', '.join(d.rigs)})")
    if cfg.camera.rig != "auto":
        print(f"note: {cfg.name} renders with camera.rig = {cfg.camera.rig!r};"
              " --set camera.rig=auto uses these cuts")
    for line in format_cuts(shots, grid):
        print(line)
    return 0


def cmd_still(args) -> int:
    from mvrender import pipeline

    report = {} if args.json else None
    out = pipeline.still(request(args), args.time, args.output, report=report)
    if report is not None:
        print(json.dumps({"image": str(out), **report}, indent=1))
    else:
        print(f"wrote {out}")
    return 0


def cmd_demo(args) -> int:
    from mvrender import pipeline

    req = pipeline.demo_request(config=args.config, overrides=args.overrides, output=args.output,
                                quiet=args.quiet)
    print(f"wrote {pipeline.render(req)}")
    return 0


def cmd_poses(args) -> int:
    from mvrender import pipeline

    path, lib = pipeline.solve_poses(pipeline.Request(midi=Path("-"), kit=args.kit, profile=args.profile))
    worst = max(p.error for p in lib.down.values())
    edited = sum(p.edited for p in list(lib.down.values()) + list(lib.up.values()))
    print(f"{path}: {len(lib.down)} DOWN + {len(lib.up)} UP poses "
          f"({edited} hand-edited kept), worst contact error {worst * 1000:.3f} mm")
    return 0


def cmd_export(args) -> int:
    from mvrender import pipeline

    res = pipeline.export(request(args), fps=args.fps)
    audio = f", audio {res.audio}" if res.audio is not None else ""
    print(f"wrote {res.output}: {res.frames} frames at {res.fps:g} fps ({res.keys} keys){audio}")
    return 0


def _part_summary(part) -> str:
    from mvrender.transcribe.network import GM_NAMES

    counts = ", ".join(f"{GM_NAMES.get(n, n)} {c}" for n, c in part.counts().items())
    return f"{len(part.notes)} hits ({counts}), {part.bpm:.1f} bpm, {len(part.beats)} beats"


def cmd_transcribe(args) -> int:
    from mvrender import pipeline

    done = pipeline.transcribe(args.audio, args.output, quiet=args.quiet)
    print(f"wrote {done.midi}: {_part_summary(done.part)}")
    return 0


def cmd_compare(args) -> int:
    from mvrender.video.compare import compare_files

    if args.tolerance is not None and not args.tolerance >= 0:   # nan would let everything pass
        raise MvrenderError(f"{args.tolerance} is not a number >= 0", field="--tolerance")
    result = compare_files(args.a, args.b, args.diff)
    verdict = ""
    failed = args.tolerance is not None and result.value(args.metric) > args.tolerance
    if args.tolerance is not None:
        verdict = f"  {args.metric} {'exceeds' if failed else 'within'} tolerance {args.tolerance:g}"
    print(f"{result}{verdict}")
    if args.diff is not None:
        print(f"wrote {args.diff}")
    return 1 if failed else 0


def cmd_studio(args) -> int:
    from mvrender.studio.server import serve

    try:
        serve(request(args), args.host, args.port, args.save_dir,
              announce=lambda line: print(line, flush=True))
    except KeyboardInterrupt:
        print("mvrender studio: stopped", file=sys.stderr)
    return 0


COMMANDS = {
    "compare": cmd_compare,
    "render": cmd_render,
    "motion": cmd_motion,
    "check": cmd_check,
    "still": cmd_still,
    "demo": cmd_demo,
    "poses": cmd_poses,
    "export": cmd_export,
    "studio": cmd_studio,
    "transcribe": cmd_transcribe,
}
