"""Command-line parsers of the recordings: `export`, `episodes`, `replay-compare` and
`bench recording`. Registered in server/cli/main.py; the heavy imports happen only when a
command runs.
"""

from __future__ import annotations

import argparse
import sys

from server.cli.generate import given


def add_bench_recording(benches: argparse._SubParsersAction) -> None:
    r = benches.add_parser("recording", help="recorder throughput, on_tick cost, memory, export")
    r.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    r.add_argument("--ticks", type=int,
                   help="ticks of the long episode (30,000 = 10 min at 50 Hz)")
    r.add_argument("--paced-s", type=float,
                   help="seconds of the paced 50 Hz runs (with and without recording)")

    def run_recording(args: argparse.Namespace) -> int:
        from server.bench.recording_bench import run_recording_benchmark
        from server.io.json_out import write_json

        write_json(run_recording_benchmark(**given(args, ticks="ticks", paced_s="paced_s")),
                   args.json)
        return 0

    r.set_defaults(run=run_recording)


def add_export(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("export", help="export recorded episodes as a dataset")
    p.add_argument("episodes", nargs="*", metavar="EPISODE",
                   help="episode ids or folders (default: every closed episode, oldest first)")
    p.add_argument("--format", choices=("lerobot",), default="lerobot",
                   help="dataset format (LeRobot v3.0)")
    p.add_argument("--out", required=True, help="dataset folder to create")
    p.add_argument("--root", default="data", help="data folder holding episodes/")
    p.add_argument("--joint-naming", choices=("model", "lerobot_g1"),
                   help="joint names: the model's (<joint>.pos/.vel, state = q, q̇, pelvis; the "
                        "default) or LeRobot's G1 robot's (kLeftHipPitch.q, state = the 29 q)")
    p.add_argument("--video", action="store_true",
                   help="render a video per episode from the recorded states (needs PyAV)")
    p.add_argument("--video-size", metavar="WxH", help="video size in px")
    p.add_argument("--vcodec", help="video codec (libsvtav1, h264)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")

    def run(args: argparse.Namespace) -> int:
        import json
        from pathlib import Path

        from recordings.dataset.export_lerobot import ExportCfg, export_lerobot

        size = {}
        if args.video_size is not None:
            try:
                width, height = (int(v) for v in args.video_size.lower().split("x"))
            except ValueError:
                raise ValueError(f"--video-size must be WIDTHxHEIGHT, got {args.video_size!r}"
                                 ) from None
            size["video_size"] = (width, height)
        summary = export_lerobot(ExportCfg(
            out=Path(args.out), root=Path(args.root), episodes=args.episodes or None,
            video=args.video, overwrite=args.overwrite, **size,
            **given(args, vcodec="vcodec", joint_naming="joint_naming")))
        print(json.dumps(summary))
        return 0

    p.set_defaults(run=run)


def add_episodes(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("episodes", help="list recorded episodes (and recover crashed ones)")
    p.add_argument("--root", default="data", help="data folder holding episodes/")
    p.add_argument("--recover", action="store_true",
                   help="close episodes a crash left open (marked interrupted)")

    def run(args: argparse.Namespace) -> int:
        import json

        from recordings.recorder import Recorder

        with Recorder(args.root) as recorder:
            if args.recover:
                for episode in recorder.recover():
                    print(f"recovered {episode} (interrupted)", file=sys.stderr)
            for episode in recorder.list_episodes():
                print(json.dumps(episode))
        return 0

    p.set_defaults(run=run)


def add_replay_compare(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("replay-compare",
                            help="re-run a recorded episode under other gains or another policy "
                                 "and print both runs side by side")
    p.add_argument("episode", metavar="EPISODE", help="episode id or folder")
    p.add_argument("--root", default="data", help="data folder holding episodes/")
    p.add_argument("--eta", type=float, default=None, help="feedforward ratio (arms, legs, waist)")
    p.add_argument("--omega-n", type=float, default=None, help="natural frequency in rad/s")
    p.add_argument("--policy", default=None, help="another policy (ik, loco-ik, checkpoint:PATH)")
    p.add_argument("--baseline", choices=("replay", "recording"), default="replay",
                   help="compare against a replay under the recorded settings (same clock, "
                        "default) or against the live recording itself")
    p.add_argument("--json", default=None, metavar="FILE", help="also write both reports")

    def run(args: argparse.Namespace) -> int:
        import json

        from recordings.compare import compare_reports, episode_report
        from recordings.reader import open_episode
        from recordings.replay_compare import replay_episode

        if args.baseline == "recording":
            baseline, label = episode_report(open_episode(args.root, args.episode)), "recorded"
        else:
            baseline, label = replay_episode(args.episode, args.root), "replay as recorded"
        other = replay_episode(args.episode, args.root, policy=args.policy, eta=args.eta,
                               omega_n=args.omega_n)
        changed = ", ".join(f"{k} {v}" for k, v in (("η", args.eta), ("ω_n", args.omega_n),
                                                      ("policy", args.policy)) if v is not None)
        print(compare_reports(baseline, other, labels=(label, f"replay ({changed or 'same'})")))
        if args.json:
            with open(args.json, "w") as f:
                json.dump({"baseline": baseline, "replay": other}, f, indent=2, default=float)
        return 0

    p.set_defaults(run=run)
