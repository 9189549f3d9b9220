"""`a2j predict`: run a trained model on your own depth frames.

    a2j predict nyu.safetensors frames/ --out results/
    a2j predict model.onnx depth.png --intrinsics 475,475,316,245 --center 320,240,600 --out r/

Reads 16-bit PNG, NYU's packed RGB PNG, .npy, ITOP .h5 (all frames) and MSRA .bin files;
folders expand to their frames. Writes ``<frame>.json`` and ``<frame>.png`` (overlay) per frame
and ``predictions.csv`` (or ``.npz``) for all frames.
"""

from __future__ import annotations

import argparse
import sys

from a2j.cli import common

HELP = "predict joints on your own depth frames (PNG, NYU PNG, .npy, ITOP .h5, MSRA .bin)"


def _numbers(text: str, n: int, what: str):
    import numpy as np

    try:
        values = np.array([float(v) for v in text.split(",")], dtype=np.float64)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} must be {n} comma-separated numbers, got {text!r}") from None
    if values.shape != (n,):
        raise argparse.ArgumentTypeError(f"{what} must be {n} comma-separated numbers, got {text!r}")
    return values


PARENTS = (common.device, common.threads, common.backend, common.strict, common.presence,
           lambda: common.bad_frames(skip=False),
           lambda: common.tracking(default=False))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    common.flag_or_positional(parser, "--checkpoint", metavar="CHECKPOINT", before="inputs",
                              help=common.CHECKPOINT_HELP)
    parser.add_argument("inputs", nargs="+", metavar="INPUT", help="depth files or folders of them")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output folder (removed again when no frame gets a result)")
    camera = parser.add_mutually_exclusive_group()
    camera.add_argument("--dataset", metavar="DATASET",
                        help="the dataset of an authors' .pth checkpoint (they record none); the frames then come "
                             "from its camera (its intrinsics). a2j checkpoints carry their own")
    camera.add_argument("--intrinsics", metavar="FX,FY,CX,CY", help="camera intrinsics in pixels (fy < 0: y up)")
    prior = parser.add_mutually_exclusive_group()
    prior.add_argument("--center", type=lambda t: _numbers(t, 3, "--center"), metavar="U,V,D",
                       help="hand centre for every frame (pixels, pixels, depth unit)")
    prior.add_argument("--box", type=lambda t: _numbers(t, 4, "--box"), metavar="X0,Y0,X1,Y1",
                       help="body box for every frame (pixels)")
    prior.add_argument("--centers", metavar="FILE", help="one centre per frame (.mat centre_pixel, .npy, text)")
    prior.add_argument("--boxes", metavar="FILE", help="one box per frame (.mat FRbndbox_test/bndbox, .npy, text)")
    parser.add_argument("--depth-scale", type=common.positive_float, default=1.0,
                        help="multiply the frames' values by this first (e.g. 1000 for metres -> mm)")
    parser.add_argument("--png-mode", choices=("auto", "raw", "packed", "gray"), default="auto",
                        help="PNG depth layout (auto: 16-bit raw, NYU's RGB packing, or 8-bit gray)")
    parser.add_argument("--anchor-joint", "--joint", dest="anchor_joint", default=None, metavar="NAME|INDEX",
                        help="joint whose informative anchors the overlay and the viewer show (default: joint 0)")
    parser.add_argument("--rerun", metavar="FILE.rrd", default=None,
                        help="also log every frame to a Rerun recording (3D viewer; pip install 'a2j[viewer]'): "
                             "depth, 2D and 3D skeleton, the crop's point cloud, the joint's anchors")
    parser.add_argument("--table", choices=("csv", "npz"), default="csv", help="all-frames file format")
    parser.add_argument("--no-overlay", action="store_true", help="skip the overlay PNGs")
    parser.add_argument("--batch-size", type=common.positive_int, default=8,
                        help="frames per network call (default: 8)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the results of an earlier a2j predict in --out (its table and the JSON and "
                             "PNG files it lists) instead of refusing the folder")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from a2j.camera import Intrinsics
    from a2j.data.frames import list_frames
    from a2j.fileio import lock_folder
    from a2j.inference.outputs import earlier_results, publish, resolve_joint, result_names, staging, write_table
    from a2j.inference.predictor import Predictor
    from a2j.inference.tracker import default_max_hands

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    out = common.check_out_dir(args.out)
    predictor = Predictor(args.checkpoint, device=common.resolve_device(args.device), backend=args.backend,
                          dataset=args.dataset, strict_camera=args.strict, batch_size=args.batch_size,
                          threads=args.threads, presence_threshold=args.presence_threshold)
    spec = predictor.spec
    # --intrinsics, else the checkpoint's camera (its metadata; an authors' file: --dataset's)
    intrinsics = Intrinsics.parse(args.intrinsics) if args.intrinsics else None
    joint = resolve_joint(args.anchor_joint, spec.joint_names)
    refs = list_frames(args.inputs, png_mode=args.png_mode, defer_errors=args.skip_bad)
    priors = None
    if args.centers or args.boxes:
        from a2j.data.readers.prior_files import read_boxes, read_centers

        priors = read_centers(args.centers) if args.centers else read_boxes(args.boxes)
        if len(priors) != len(refs):
            raise ValueError(f"{args.centers or args.boxes}: {len(priors)} priors for {len(refs)} frames (one per "
                             "input frame, in order; a dataset's prior file listing only its valid or test frames "
                             "fits `a2j test`, not the raw depth file)")
    # The folder is created by the first result written: a run that predicts nothing leaves nothing.
    viewer = None
    if args.rerun:
        from a2j.inference.viewer import RerunViewer

        viewer = RerunViewer(spec, path=args.rerun, joint=joint)
    # With --depth-scale the user vouches for the values' unit; without it, 8-bit PNGs are refused for metric models.
    unit = spec.depth_unit if args.depth_scale == 1.0 else None
    names = result_names(refs)
    if args.track and any(v is not None for v in (args.center, args.box, args.centers, args.boxes)):
        raise ValueError("--track finds the hand and follows it from frame to frame; it takes no --center, --box, "
                         "--centers or --boxes (use --no-track with them)")
    given = any(v is not None for v in (args.center, args.box, args.centers, args.boxes))
    if given and (args.max_hands or 1) > 1:
        raise ValueError("--max-hands finds the hands itself; it takes no --center, --box, --centers or --boxes")
    # several hands without --track: each frame's hands on their own (ids 0, 1, ... from the nearest)
    hands = 1 if given else args.max_hands or default_max_hands(predictor)
    tracker = common.make_tracker(args, predictor) if args.track else None
    results, failures = [], []
    with lock_folder(out, "predict"):  # one writer; a folder that gets no result is removed again
        earlier = earlier_results(out)
        if earlier and not args.overwrite:
            raise ValueError(f"--out {out}: holds the results of an earlier a2j predict ({earlier[0].name}); "
                             "choose another folder, or pass --overwrite to replace them")
        # The run writes into a hidden folder inside --out and is published only once its table is
        # written: a refused, failed or killed run leaves the earlier results as they were, and never
        # frames without a table
        with staging(out) as stage:
            bar = tqdm(total=len(refs), unit="frame", disable=len(refs) < 2, file=sys.stderr)
            try:
                _run_frames(args, predictor, refs, priors, intrinsics, joint, unit, stage, bar, names, results,
                            failures, viewer, tracker, hands)
            except BaseException:
                bar.leave = False  # clear the bar, so that the error message stands on its own line
                bar.close()
                raise
            finally:
                if viewer is not None:
                    viewer.close()
            bar.close()
            table = None
            if results:
                table = out / write_table(stage / f"predictions.{args.table}", results, spec.joint_names).name
                publish(stage, out, table.name, earlier)
    if table is not None:
        what = "JSON per frame" + ("" if args.no_overlay else ", overlay PNG")
        print(f"{len(results)} frame(s) -> {out}/ ({what}, {table.name})"
              + (f"; Rerun recording {args.rerun}" if args.rerun else ""))
    for name, message in failures:
        # the messages name the frame already
        print(f"skipped: {message}" if message.startswith(name) else f"skipped {name}: {message}", file=sys.stderr)
    if not results:
        first = f"; first: {failures[0][1]}" if failures else ""
        raise ValueError(f"no frame could be predicted ({len(failures)} unusable{first})")
    return 0


def _run_frames(args, predictor, refs, priors, intrinsics, joint, unit, out, bar, names, results, failures,
                viewer=None, tracker=None, hands=1) -> None:
    """Predict ``refs`` chunk by chunk (with ``tracker``: frame by frame, in order); write each frame's
    JSON and overlay (on a writer thread); collect results / failures."""
    from a2j.inference.outputs import FrameWriter

    with FrameWriter(out, predictor.spec, joint, overlay=not args.no_overlay) as writer:
        _frames(args, predictor, refs, priors, intrinsics, unit, writer, bar, names, results, failures, viewer,
                tracker, hands)


def _frames(args, predictor, refs, priors, intrinsics, unit, writer, bar, names, results, failures, viewer,
            tracker, hands) -> None:
    import numpy as np

    from a2j.inference.outputs import check_finite, check_plausible
    from a2j.inference.tracker import TrackedHand

    spec = predictor.spec
    for start in range(0, len(refs), predictor.batch_size):
        chunk, depths = [], []
        for i in range(start, min(start + predictor.batch_size, len(refs))):
            try:
                depths.append(refs[i].load(unit) * np.float32(args.depth_scale))
                chunk.append(i)
            except ValueError as err:  # unreadable file, or 8-bit levels for a metric model
                if not args.skip_bad:
                    raise
                failures.append((_frame_name(refs[i]), str(err)))
        frame_names = [_frame_name(refs[i]) for i in chunk]
        per_frame = [(args.center if args.center is not None else priors[i] if args.centers else None,
                      args.box if args.box is not None else priors[i] if args.boxes else None) for i in chunk]
        try:
            if tracker is not None:
                chunk_results = _track(tracker, depths, frame_names, intrinsics, args.skip_bad, failures)
            elif hands > 1:
                chunk_results = _hands(predictor, depths, frame_names, intrinsics, hands, args.skip_bad, failures)
            else:
                chunk_results = (_predict(predictor, depths, per_frame, frame_names, intrinsics, args.skip_bad,
                                          failures) if chunk else [])
        finally:
            bar.update(min(start + predictor.batch_size, len(refs)) - start)
        for i, depth, result in zip(chunk, depths, chunk_results, strict=True):
            if result is None:
                continue
            try:
                check_finite(result, _frame_name(refs[i]))  # a NaN/inf pose is never written
                warning = check_plausible(result, _frame_name(refs[i]), args.strict)
            except ValueError as err:
                if not args.skip_bad:
                    raise
                failures.append((_frame_name(refs[i]), str(err)))
                continue
            if warning:
                bar.write(f"warning: {warning}", file=sys.stderr)
            stem = names[i]  # unique over all inputs (a.npy, a.png -> a.npy, a.png)
            result.name = stem
            result.extra["source"] = {"path": str(refs[i].path), "index": refs[i].index}
            result.extra["dataset"] = spec.name
            result.extra["depth_unit"] = spec.depth_unit
            # a presence head that says no hand: the pose stays in the record, the hand list is empty
            gone = result.presence is not None and not result.present
            result.extra.setdefault("hands", [] if gone else [TrackedHand.of(result, spec).to_record(spec.depth_unit)])
            writer.submit(stem, result.to_dict(spec.joint_names), depth, result)
            if viewer is not None:
                viewer.log(depth, result, intrinsics, index=len(results))
            results.append(result)


def _frame_name(ref) -> str:
    """``path`` or ``path[index]`` for a frame of a multi-frame file: how messages name it."""
    return f"{ref.path}" + ("" if ref.index is None else f"[{ref.index}]")


def _each(depths, names, skip_bad, failures, step):
    """``step(depth, name)`` on every frame in order: its result, or (with ``skip_bad``) None where the
    frame is unusable, which ``failures`` then names."""
    results = []
    for depth, name in zip(depths, names, strict=True):
        try:
            results.append(step(depth, name))
        except ValueError as err:
            if not skip_bad:
                raise
            failures.append((name, str(err)))
            results.append(None)
    return results


def _track(tracker, depths, names, intrinsics, skip_bad, failures):
    """The frames through ``tracker`` in order: each one's pose (its first hand, smoothed), None where no hand is."""

    def step(depth, name):
        frame = tracker.update(depth, intrinsics=intrinsics, name=name)
        pose = frame.pose()
        if pose is None:
            failures.append((name, f"{name}: no hand (or body) found in the frame"))
        else:
            pose.extra["hands"] = [h.to_record(tracker.predictor.spec.depth_unit) for h in frame.hands]
        return pose

    return _each(depths, names, skip_bad, failures, step)


def _hands(predictor, depths, names, intrinsics, max_hands, skip_bad, failures):
    """Each frame's hands on their own (``--max-hands`` without ``--track``): the nearest as the frame's
    pose, every one in its ``"hands"``; a frame where none is kept gets the nearest candidate's pose, whose
    presence score says why (``"hands": []``)."""
    from a2j.inference.tracker import TrackedHand

    spec = predictor.spec

    def step(depth, name):
        depth = predictor.check_frame(depth, intrinsics=intrinsics, name=name)  # once, for both calls
        found = predictor.predict_hands(depth, intrinsics=intrinsics, max_hands=max_hands, name=name, checked=True)
        result = found[0] if found else predictor.predict(depth, intrinsics=intrinsics, name=name, checked=True)
        if found:
            result.extra["hands"] = [TrackedHand.of(p, spec, id=k).to_record(spec.depth_unit)
                                     for k, p in enumerate(found)]
        return result

    return _each(depths, names, skip_bad, failures, step)


def _predict(predictor, depths, priors, names, intrinsics, skip_bad, failures):
    """The chunk batched; with ``skip_bad`` a failing chunk is retried frame by frame."""
    centers = [p[0] for p in priors] if any(p[0] is not None for p in priors) else None
    boxes = [p[1] for p in priors] if any(p[1] is not None for p in priors) else None
    try:
        return predictor.predict_batch(depths, intrinsics=intrinsics, centers=centers, boxes=boxes, names=names)
    except ValueError:
        if not skip_bad:
            raise
    given = iter(priors)  # frame by frame, in order (names may repeat)

    def step(depth, name):
        center, box = next(given)
        return predictor.predict(depth, intrinsics=intrinsics, center=center, box=box, name=name)

    return _each(depths, names, skip_bad, failures, step)
