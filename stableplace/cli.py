"""The ``stableplace`` command line.

Every user error is one line on stderr (``error: …``) and exit status 2; see
:mod:`stableplace.errors`. Output paths are checked before any long work
(:mod:`stableplace.io`). Conventions: choices are typed (help lists them), lists are
comma-separated (``--categories a,b``), counts are positive. Old option spellings stay
accepted as hidden aliases for one release (``_alias``).
"""

from __future__ import annotations

import json
import math
import signal
import sys
from pathlib import Path
from typing import Literal, Optional

import typer

from stableplace import __version__
from stableplace.console import status
from stableplace.errors import StableplaceError
from stableplace.io import check_output_file, check_output_folder
from stableplace.objects.spec import split_list
from stableplace.parallel import Executor

# Plain help (no rich markup): "[ray]" in a help text stays visible, flags read as flags.
_TYPER = {"rich_markup_mode": None}
app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, **_TYPER,
                  help="Diverse stable placements of rigid objects on a plane, and regrasping.")
objects_app = typer.Typer(help="The procedural mechanical-part catalog.", **_TYPER)
dataset_app = typer.Typer(help="Ground-truth datasets from random drops in PyBullet.", **_TYPER)
app.add_typer(objects_app, name="objects")
app.add_typer(dataset_app, name="dataset")

Split = Literal["train", "test"]
SplitOrAll = Literal["train", "test", "all"]
ExecutorKind = Literal["process", "ray"]
PlacementSource = Literal["predicted", "oracle"]


def _show_version(value: bool) -> None:
    if value:
        typer.echo(f"stableplace {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", is_eager=True,
                                       callback=_show_version,
                                       help="Print the version and exit.")):
    """Diverse stable placements of rigid objects on a plane, and regrasping."""


def _print_json(data) -> None:
    typer.echo(json.dumps(data, indent=1))


def _alias(spelling: str, now: str):
    """A hidden old spelling of an option (now ``now``), accepted for one release."""
    return typer.Option(None, spelling, hidden=True, help=f"Old spelling of {now}.")


def _check_positive(**counts: int) -> None:
    """Counts given on the command line must be at least 1 (names: ``per_object`` →
    ``--per-object``)."""
    for name, value in counts.items():
        if value < 1:
            raise StableplaceError(f"--{name.replace('_', '-')} must be a positive integer, "
                                   f"got {value}")


# -- objects ------------------------------------------------------------------------------
@objects_app.command("list")
def objects_list(split: Optional[SplitOrAll] = typer.Option(None, help="Only this split."),
                 as_json: bool = typer.Option(False, "--json", help="Machine-readable output.")):
    """List the catalog's categories, their splits and parameter ranges."""
    from stableplace.objects.catalog import describe
    entries = describe(split)
    if as_json:
        _print_json({"categories": entries})
        return
    for e in entries:
        flags = ", ".join(e["splits"]) + (" (held out of training)" if e["held_out"] else "")
        typer.echo(f"{e['name']:<24} {e['title']:<28} {flags}")


@objects_app.command("make")
def objects_make(category: str = typer.Argument(..., help="Catalog category, e.g. t_nut."),
                 seed: int = typer.Option(0, help="Instance seed."),
                 split: Split = typer.Option("train", help="Parameter ranges."),
                 out: Path = typer.Option(..., "-o", "--out", help="OBJ, STL or PLY file.")):
    """Make one catalog part and write its mesh (metres)."""
    from stableplace.objects.catalog import make_part
    from stableplace.objects.meshio import save_mesh
    check_output_file(out)
    part = make_part(category, seed, split)
    save_mesh(part, out)
    typer.echo(f"{part.name}: {len(part.mesh.faces)} faces, extent {part.extent * 1000:.1f} mm,"
               f" mass {part.mass * 1000:.1f} g -> {out}")


# -- dataset ------------------------------------------------------------------------------
# Options of every command whose per-object work runs on an executor (stableplace.parallel).
# Functions, not shared objects: each command gets its own typer.Option.
def _workers_option():
    return typer.Option(1, help="Worker processes (with --executor ray: CPUs of the local "
                                "Ray instance).")


def _threads_option(zero: str = "the cores free now: usable cores less the load average"):
    return typer.Option(0, help=f"CPU threads for torch (0: {zero}).")


def _executor_option():
    return typer.Option("process", help="process (a local pool) or ray (a Ray cluster; "
                                        "pip install 'stableplace[ray]').")


def _per_category_option(default: int, help: str):
    return typer.Option(default, "--per-category", help=help)


def _address_option():
    return typer.Option(None, help="--executor ray: address of a running cluster ('auto' "
                                   "or HOST:PORT); default: start a local instance.")


@dataset_app.command("build")
def dataset_build(
        out: Path = typer.Option(..., "-o", "--out", help="Dataset folder (created)."),
        split: SplitOrAll = typer.Option("train", help="Catalog split."),
        categories: Optional[str] = typer.Option(None, help="Comma-separated categories."),
        per_category: int = _per_category_option(11, "Catalog instances per category."),
        first_seed: int = typer.Option(0, help="Catalog seed of each category's first "
                                               "instance (e.g. 11: parts the default "
                                               "training set does not have)."),
        meshes: Optional[list[str]] = typer.Option(
            None, help="Comma-separated mesh/URDF files or category folders instead of "
                       "the catalog."),
        scale: float = typer.Option(1.0, help="Scale applied to --meshes (0.001 for mm)."),
        skip_unreadable: bool = typer.Option(
            False, help="List the --meshes files that cannot be read and build the others "
                        "(default: stop at the first)."),
        drops: int = typer.Option(1000, help="Random drops per object (paper: 1000)."),
        touching: int = typer.Option(200, help="Touching placements per object for D."),
        observations: int = typer.Option(4, help="Observed clouds per object, in stable "
                                                 "initial placements cycling through types."),
        seed: int = typer.Option(0, help="Simulation seed."),
        workers: int = _workers_option(),
        executor: ExecutorKind = _executor_option(),
        address: Optional[str] = _address_option(),
        overwrite: bool = typer.Option(False, help="Rebuild finished objects."),
        quiet: bool = typer.Option(False, help="No progress bar."),
        old_per_category: Optional[int] = _alias("--objects-per-category", "--per-category"),
        old_touching: Optional[int] = _alias("--placements", "--touching")):
    """Drop objects in PyBullet and store their placements and types, one HDF5 file each."""
    from stableplace.dataset.build import Recipe, build_dataset, catalog_specs, object_specs
    per_category = per_category if old_per_category is None else old_per_category
    touching = touching if old_touching is None else old_touching
    _check_positive(drops=drops, workers=workers, per_category=per_category)
    if min(touching, observations, first_seed) < 0:
        raise StableplaceError("--touching, --observations and --first-seed must not be "
                               "negative")
    run_on = Executor(executor, workers, address)
    check_output_folder(out)
    if meshes:
        from stableplace.objects.meshio import load_objects
        unreadable: list[str] | None = [] if skip_unreadable else None
        objects = load_objects(split_list(meshes), scale=scale, unreadable=unreadable)
        for why in unreadable or []:
            typer.echo(f"skipped: {why}", err=True)
        if not objects:
            raise StableplaceError("none of the --meshes files can be read")
        specs = object_specs(objects)
    else:
        specs = catalog_specs(split, per_category, split_list(categories) or None, first_seed)
    recipe = Recipe(drops=drops, placements=touching, observations=observations, seed=seed)
    manifest = build_dataset(out, specs, recipe, run_on,
                             overwrite=overwrite, show_progress=not quiet)
    typer.echo(f"{len(manifest['objects'])} objects in {out}")


@dataset_app.command("label-refined")
def dataset_label_refined(
        data: Path = typer.Argument(..., help="Dataset folder (training objects)."),
        weights: Optional[Path] = typer.Option(None, help="Folder of trained networks "
                                                          "(default: the bundled weights)."),
        per_object: int = typer.Option(32, help="Refined placements labelled per object."),
        seed: int = typer.Option(0, help="Seed."),
        workers: int = _workers_option(),
        executor: ExecutorKind = _executor_option(),
        address: Optional[str] = _address_option(),
        quiet: bool = typer.Option(False, help="No progress bar.")):
    """Label R's own outputs on training objects by simulation: D's hard negatives."""
    _label_candidates(data, weights, per_object, seed, workers, executor, address, quiet,
                      "refined")


@dataset_app.command("label-hull")
def dataset_label_hull(
        data: Path = typer.Argument(..., help="Dataset folder (training objects)."),
        weights: Optional[Path] = typer.Option(None, help="Folder of trained networks "
                                                          "(default: the bundled weights)."),
        per_object: int = typer.Option(32, help="Most probable hull poses labelled per "
                                                "object."),
        seed: int = typer.Option(0, help="Seed (which observation)."),
        workers: int = _workers_option(),
        executor: ExecutorKind = _executor_option(),
        address: Optional[str] = _address_option(),
        quiet: bool = typer.Option(False, help="No progress bar.")):
    """Label the stable poses of the observed cloud's hull (the predictor's hull proposals)
    on training objects by simulation: D's hard cases on unfamiliar shapes."""
    _label_candidates(data, weights, per_object, seed, workers, executor, address, quiet,
                      "hull")


def _label_candidates(data: Path, weights: Optional[Path], per_object: int, seed: int,
                      workers: int, executor: str, address: Optional[str], quiet: bool,
                      source: str) -> None:
    from stableplace.dataset.refined import SOURCES
    from stableplace.labelling import label_dataset
    _check_positive(per_object=per_object, workers=workers)
    run_on = Executor(executor, workers, address)
    if not (data / "manifest.json").is_file():
        raise StableplaceError(f"{data}: not a stableplace dataset folder (no manifest.json)")
    summary = label_dataset(data, weights, per_object, seed, run_on, not quiet, source)
    share = summary["stable"] / max(summary["placements"], 1)
    typer.echo(f"{summary['labelled']} objects labelled, {summary['placements']} placements, "
               f"{100 * share:.1f} % stable -> {data / SOURCES[source]}")


@dataset_app.command("info")
def dataset_info(path: Path = typer.Argument(..., help="Dataset folder or object .h5 file."),
                 as_json: bool = typer.Option(False, "--json", help="Machine-readable output.")):
    """Summarise a dataset: objects, drops and placement types."""
    from stableplace.dataset.storage import object_files, read_object, summarize
    entries = [summarize(read_object(p), p) for p in object_files(path)]
    if as_json:
        _print_json({"path": str(path), "objects": entries})
        return
    for e in entries:
        freqs = " ".join(f"{t['frequency']:.2f}" for t in e["types"])
        points = sum(o["points"] for o in e["observations"])
        typer.echo(f"{e['name']:<32} {e['category']:<22} {e['split']:<6} drops {e['drops']:>5}"
                   f"  observations {len(e['observations'])} ({points} points)"
                   f"  types {len(e['types']):>2}: {freqs}")
    typer.echo(f"{len(entries)} objects")


# -- observe ------------------------------------------------------------------------------
@app.command("observe")
def observe_command(
        source: Path = typer.Argument(..., help="Mesh (OBJ/STL/PLY) or URDF file, or a "
                                                "catalog part category[:seed]."),
        out: Optional[Path] = typer.Option(None, "-o", "--out",
                                           help="Cloud file: .ply, .pcd, .npy, .xyz"),
        frames: Optional[Path] = typer.Option(None, help="Also (or instead) write the "
                                              "cameras' depth frames of the whole scene "
                                              "to this folder."),
        placement: str = typer.Option("initial", help="'initial' or a placement type id."),
        views: int = typer.Option(6, help="Depth cameras around and above the object."),
        depth_noise: bool = typer.Option(False, help="Apply the depth-noise model."),
        seed: int = typer.Option(0, help="Seed of placement, cameras and noise."),
        scale: float = typer.Option(1.0, help="Mesh scale (0.001 for millimetres)."),
        beside: Optional[str] = typer.Option(None, help="--frames: a second object on the "
                                             "table (mesh, URDF or category[:seed])."),
        beside_offset: Optional[str] = typer.Option(None, help="--frames: X,Y (m) from "
                                                    "the object to the second one."),
        table_pose: Optional[str] = typer.Option(None, help="The table's pose in the "
                                                 "written world: X,Y,Z,ROLL,PITCH,YAW "
                                                 "(m, degrees)."),
        pose_out: Optional[Path] = typer.Option(None, help="Write the object's pose (JSON, "
                                                "written world frame) here."),
        old_noise: bool = typer.Option(False, "--noise", hidden=True,
                                       help="Old spelling of --depth-noise.")):
    """Observe an object resting on the table with simulated depth cameras."""
    from stableplace.geometry.cloud_io import CLOUD_SUFFIXES, write_cloud
    from stableplace.io import write_json_atomic
    from stableplace.observation import observe, observe_frames, pose_from_xyz_rpy
    if out is None and frames is None:
        raise StableplaceError("give -o CLOUD, --frames DIR or both")
    if frames is None and (beside is not None or beside_offset is not None):
        raise StableplaceError("--beside and --beside-offset need --frames")
    if out is not None:
        if out.suffix.lower() not in CLOUD_SUFFIXES:
            raise StableplaceError(f"{out}: unsupported cloud format; use one of "
                                   f"{', '.join(CLOUD_SUFFIXES)}")
        check_output_file(out)
    if frames is not None:
        check_output_folder(frames, "--frames")
    if pose_out is not None:
        check_output_file(pose_out, "--pose-out")
    world = None if table_pose is None else pose_from_xyz_rpy(
        _numbers(table_pose, "X,Y,Z,ROLL,PITCH,YAW", "--table-pose"))
    offset = None if beside_offset is None else _numbers(beside_offset, "X,Y",
                                                         "--beside-offset")
    noise = depth_noise or old_noise
    with status(f"observing {source} with {views} cameras"):
        if out is not None:
            cloud, pose = observe(source, placement, views=views, noise=noise, seed=seed,
                                  scale=scale)
            if world is not None:
                cloud, pose = (cloud.transformed(world.rotation, world.translation),
                               world @ pose)
        if frames is not None:
            _, pose = observe_frames(source, frames, placement, views=views, noise=noise,
                                     seed=seed, scale=scale, beside=beside,
                                     beside_offset=offset, table_pose=world)
    if frames is not None:
        typer.echo(f"{views} depth frames -> {frames}")
    if out is not None:
        write_cloud(cloud, out)
        typer.echo(f"{len(cloud)} points from {views} views -> {out}")
    if pose_out is not None:
        write_json_atomic(pose_out, pose.to_dict())


def _numbers(text: str, names: str, option: str) -> list[float]:
    """``text`` as the comma-separated numbers that ``names`` spells (``"X,Y,Z"``), or a
    one-line error naming ``option``: the one parser of the options that take a point, an
    offset or a pose."""
    count = len(names.split(","))
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise StableplaceError(f"{option} must be {names}: {count} comma-separated numbers, "
                               f"got {text!r}")
    return values


# -- fuse ---------------------------------------------------------------------------------
@app.command("fuse")
def fuse_command(
        frames: Path = typer.Argument(..., help="Camera folder: camera.json and depth images."),
        out: Path = typer.Option(..., "-o", "--out", help="Cloud file: .ply, .pcd, .npy, .xyz"),
        voxel_size: Optional[float] = typer.Option(None, help="Averaging voxel (m; default "
                                                   "0.001)."),
        max_depth: Optional[float] = typer.Option(None, help="Drop readings farther than "
                                                  "this (m; default 1.0).")):
    """Fuse a camera folder's depth frames into one world-frame cloud with normals."""
    from stableplace.geometry.cloud_io import CLOUD_SUFFIXES, write_cloud
    from stableplace.perception.fusion import fuse
    if out.suffix.lower() not in CLOUD_SUFFIXES:
        raise StableplaceError(f"{out}: unsupported cloud format; use one of "
                               f"{', '.join(CLOUD_SUFFIXES)}")
    check_output_file(out)
    given = {name: value for name, value in (("voxel_size", voxel_size),
                                              ("max_depth", max_depth)) if value is not None}
    with status(f"fusing {frames}"):
        cloud = fuse(frames, **given)
    write_cloud(cloud, out)
    typer.echo(f"{len(cloud)} points -> {out}")


# -- segment ------------------------------------------------------------------------------
@app.command("segment")
def segment_command(
        scene: Path = typer.Argument(..., help="Scene cloud (.ply .pcd .npy .xyz): table "
                                               "and objects, any frame."),
        out: Path = typer.Option(..., "-o", "--out", help="Object cloud in the table frame: "
                                                          ".ply, .pcd, .npy, .xyz"),
        near: Optional[str] = typer.Option(None, help="X,Y,Z (input frame, metres): take "
                                                      "the object nearest this point."),
        table_out: Optional[Path] = typer.Option(None, help="Also write table_from_input, "
                                                            "the plane and the clusters as "
                                                            "JSON here."),
        as_json: bool = typer.Option(False, "--json", help="Print the JSON.")):
    """Find the table in a scene cloud and cut out the object standing on it."""
    from stableplace.geometry.cloud_io import CLOUD_SUFFIXES, read_cloud, write_cloud
    from stableplace.perception.segment import segment
    if out.suffix.lower() not in CLOUD_SUFFIXES:
        raise StableplaceError(f"{out}: unsupported cloud format; use one of "
                               f"{', '.join(CLOUD_SUFFIXES)}")
    check_output_file(out)
    if table_out is not None:
        check_output_file(table_out, "--table-out")
    point = None if near is None else _numbers(near, "X,Y,Z", "--near")
    with status(f"segmenting {scene}", quiet=as_json):
        cloud = read_cloud(scene)
        result = segment(cloud, near=point)
    data = {"input": str(scene), "output": str(out), **result.to_dict()}
    write_cloud(result.object_cloud, out)
    if table_out is not None:
        from stableplace.io import write_json_atomic
        write_json_atomic(table_out, data)
    if as_json:
        _print_json(data)
        return
    chosen = next(k for k, c in enumerate(result.clusters) if c.chosen)
    typer.echo(f"{len(result.object_cloud)} of {len(cloud)} points: cluster {chosen + 1} of "
               f"{len(result.clusters)} -> {out}")
    typer.echo("table_from_input:")
    for row in result.table_from_input.matrix:
        typer.echo("  " + " ".join(f"{v:+.6f}" for v in row))


# -- predict ------------------------------------------------------------------------------
def _segment_option():
    return typer.Option(False, help="The cloud is a scene: cut the object from its table "
                                    "first.")


def _near_option():
    return typer.Option(None, help="With --segment: X,Y,Z near the object to pick (input "
                                   "frame).")


@app.command("predict")
def predict_command(
        source: Path = typer.Argument(..., help="Point cloud (.ply .pcd .npy .xyz), or a "
                                                "mesh/URDF or catalog part category[:seed] "
                                                "to observe."),
        out: Optional[Path] = typer.Option(None, "-o", "--out", help="placements.json "
                                           "(without it, the result is printed)."),
        segment: bool = _segment_option(),
        near: Optional[str] = _near_option(),
        weights: Optional[Path] = typer.Option(None, help="Folder of trained networks "
                                                          "(default: the bundled weights)."),
        noises: int = typer.Option(1024, help="Orientations generated by G."),
        threshold: float = typer.Option(0.92, help="Keep placements D scores above this."),
        verify: bool = typer.Option(False, help="Re-simulate each placement (mesh input)."),
        seed: int = typer.Option(0, help="Seed of the observation and the noises."),
        scale: float = typer.Option(1.0, help="Mesh scale (0.001 for millimetres)."),
        report: Optional[Path] = typer.Option(None, help="Also write an HTML report here."),
        threads: int = _threads_option(),
        as_json: bool = typer.Option(False, "--json", help="Print the JSON.")):
    """Predict stable placements from a point cloud (or an observed mesh)."""
    from stableplace.geometry.cloud_io import CLOUD_SUFFIXES, read_cloud
    from stableplace.geometry.pointcloud import PointCloud
    from stableplace.predict import PredictConfig
    from stableplace.predict import verify as verify_placements
    from stableplace.predict.api import predict_placements
    from stableplace.threads import use_threads
    from stableplace.weights import load_pipeline
    _check_positive(noises=noises)
    near_point = None if near is None else _numbers(near, "X,Y,Z", "--near")
    for path in (out, report):
        if path is not None:
            check_output_file(path, "-o" if path is out else "--report")
    use_threads(threads)
    obj = pose_in = None
    with status(f"reading {source}", quiet=as_json) as line:
        if source.suffix.lower() in CLOUD_SUFFIXES:
            if verify:
                raise StableplaceError("--verify needs a mesh or URDF input (a cloud has no "
                                       "shape to simulate)")
            cloud = read_cloud(source)
        else:
            if segment or near is not None:
                raise StableplaceError("--segment and --near take a scene cloud, not a mesh")
            from stableplace.objects.spec import resolve_object
            from stableplace.observation import observe
            line.update(f"observing {source}")
            obj = resolve_object(source, scale)
            cloud, pose_in = observe(obj, seed=seed)
        line.update(f"predicting placements ({noises} noises)")
        result = predict_placements(cloud, segment, near_point, load_pipeline(weights),
                                    PredictConfig(noises=noises, seed=seed,
                                                  score_threshold=threshold),
                                    observation_pose=pose_in, hint="--segment")
        prediction = result.prediction
        data = result.to_dict(str(source))
        stable = None
        if verify and obj is not None:
            line.update(f"re-simulating {len(prediction.placements)} placements")
            stable = verify_placements(obj, prediction, pose_in)
            for entry, ok in zip(data["placements"], stable):
                entry["stable"] = bool(ok)
        if report is not None:
            line.update(f"writing {report}")
            _write_predict_report(report, source, PointCloud(result.object_points),
                                  prediction, obj, pose_in, stable)
    if out is not None:
        from stableplace.io import write_json_atomic
        write_json_atomic(out, data)
    if as_json:
        _print_json(data)
        return
    if out is None:
        _print_types_table(data["types"])
    typer.echo(f"{len(prediction.placements)} placements in {len(data['types'])} types"
               + (f" -> {out}" if out else ""))


def _print_types_table(types: list[dict]) -> None:
    """The placement types of a prediction, by id: what ``predict`` shows without -o."""
    typer.echo(f"{'type':>4} {'count':>5} {'score':>6}  gravity direction (input frame)")
    for t in types:
        down = " ".join(f"{v:+.3f}" for v in t["down"])
        typer.echo(f"{t['id']:>4} {t['count']:>5} {t['score']:6.3f}  {down}")


def _write_predict_report(path: Path, source: Path, cloud, prediction, obj, pose_in,
                          stable) -> None:
    import tempfile

    from stableplace.html_report import HtmlReport
    from stableplace.report_sections import observation_section, prediction_section, timings_section
    report = HtmlReport(f"stableplace predict: {source.name}")
    with tempfile.TemporaryDirectory() as images:
        observation_section(report, cloud, Path(images), str(source))
        prediction_section(report, prediction, Path(images), obj, pose_in, stable)
        timings_section(report, prediction.timings)
        report.write(path)


# -- evaluate -----------------------------------------------------------------------------
@app.command("evaluate")
def evaluate_command(
        objects: list[str] = typer.Option(["test"], help="'test' (the catalog's unseen "
                                          "split), a dataset folder, or comma-separated "
                                          "mesh files/folders."),
        out: Path = typer.Option(..., "-o", "--out", help="Output folder."),
        methods: str = typer.Option("all", help="Comma-separated methods (ours, g_random, "
                                    "g_cd, g_l2g, no_refine, d_pn2, d_random, hull_cloud, "
                                    "hull_mesh) or 'all'."),
        select: int = typer.Option(10, help="Placements selected per object and method."),
        noises: int = typer.Option(1024, help="Orientations generated by G."),
        per_category: int = _per_category_option(9, "Test-split instances per category."),
        weights: Optional[Path] = typer.Option(None, help="Folder of trained networks "
                                                          "(default: the bundled weights)."),
        seed: int = typer.Option(0, help="Seed of the initial placements and the noises."),
        hull_proposals: Optional[int] = typer.Option(
            None, help="Stable poses of the cloud's hull that D also scores (default: the "
                       "pipeline's 32; 0: G's candidates alone, the paper's pipeline)."),
        workers: int = _workers_option(),
        executor: ExecutorKind = _executor_option(),
        address: Optional[str] = _address_option(),
        threads: int = _threads_option("the cores free now, shared among the "
                                       "workers"),
        quiet: bool = typer.Option(False, help="No progress bars."),
        as_json: bool = typer.Option(False, "--json", help="Print the averages as JSON."),
        old_per_category: Optional[int] = _alias("--objects-per-category", "--per-category")):
    """The paper's evaluation: accuracy and diversity of every method on unseen objects."""
    from stableplace.evaluate.methods import METHODS, check_methods
    from stableplace.evaluate.objects import ground_truth
    from stableplace.evaluate.report import write_report
    from stableplace.evaluate.run import EvaluationConfig, evaluate_objects
    chosen = check_methods(list(METHODS) if methods == "all" else split_list(methods))
    per_category = per_category if old_per_category is None else old_per_category
    _check_positive(select=select, noises=noises, workers=workers, per_category=per_category)
    if hull_proposals is not None and hull_proposals < 0:
        raise StableplaceError("--hull-proposals must be 0 or more")
    from stableplace.threads import resolve_threads
    resolve_threads(threads)           # a bad --threads fails now, not after the ground truth
    run_on = Executor(executor, workers, address)
    check_output_folder(out)
    records = ground_truth(split_list(objects), out / "ground_truth", per_category,
                           executor=run_on, show_progress=not quiet)
    config = EvaluationConfig(tuple(chosen), select, noises, seed,
                              str(weights) if weights else None, hull_proposals)
    results = evaluate_objects(records, config, out, run_on, show_progress=not quiet,
                               threads=threads)
    summary = write_report(results, chosen, out, {**config.__dict__, "methods": chosen})
    averages = {m: {"accuracy": v["accuracy"], "diversity": v["diversity"]}
                for m, v in summary["methods"].items()}
    if as_json:
        _print_json({"objects": summary["objects"], "methods": averages})
        return
    typer.echo(f"{summary['objects']} objects, {select} placements selected per object")
    for method, v in averages.items():
        diversity = "–" if v["diversity"] is None else f"{100 * v['diversity']:.1f} %"
        typer.echo(f"  {method:<11} accuracy {100 * v['accuracy']:5.1f} %  diversity {diversity}")
    typer.echo(f"metrics: {out / 'metrics.json'}, tables: {out / 'tables.md'}")


# -- train --------------------------------------------------------------------------------
@app.command("train")
def train_command(
        stage: Literal["generator", "refiner", "discriminator"] = typer.Argument(
            ..., help="The stage to train."),
        data: list[str] = typer.Option(..., help="Dataset folder (stableplace dataset "
                                       "build), or comma-separated folders to pool."),
        out: Path = typer.Option(..., "-o", "--out", help="Output folder (resumes if it "
                                                          "holds a checkpoint)."),
        variant: Literal["ours", "cd", "l2g", "yaw", "matched", "pn2"] = typer.Option(
            "ours", help="generator: ours, cd, l2g, yaw, matched; discriminator: ours, pn2."),
        preset: Literal["cpu", "paper"] = typer.Option(
            "cpu", help="cpu (2 cores, about an hour) or paper (GPU)."),
        epochs: int = typer.Option(20, help="Epochs."),
        steps_per_epoch: int = typer.Option(200, help="Optimiser steps per epoch."),
        batch_size: int = typer.Option(16, help="Samples per step."),
        points: int = typer.Option(1024, help="Points per input cloud."),
        refined_share: float = typer.Option(0.0, help="discriminator: share of samples from "
                                            "R's labelled outputs (dataset label-refined)."),
        hull_share: float = typer.Option(0.0, help="discriminator: share of samples from "
                                         "the labelled hull poses (dataset label-hull)."),
        hull_balanced: bool = typer.Option(False, help="discriminator: hull samples half "
                                           "stable, half not."),
        init_from: Optional[Path] = typer.Option(None, help="Start from the weights of a "
                                                 "trained folder of the same stage."),
        distributed: bool = typer.Option(False, help="One rank of a data-parallel run "
                                         "under torchrun (DDP; gloo on CPU, nccl on GPU)."),
        learning_rate: float = typer.Option(1e-3, help="Adam learning rate."),
        checkpoint_every: int = typer.Option(50, help="Steps between checkpoints."),
        seed: int = typer.Option(0, help="Seed of weights, samples and noise."),
        device: str = typer.Option("cpu", help="cpu or cuda"),
        threads: int = typer.Option(0, help="CPU threads for torch (0: torch's default)."),
        quiet: bool = typer.Option(False, help="No progress bar.")):
    """Train one stage (or a baseline variant) on a dataset."""
    if min(refined_share, hull_share) < 0 or refined_share + hull_share > 1:
        raise StableplaceError("--refined-share and --hull-share must be ≥ 0 and sum to ≤ 1")
    check_output_folder(out)
    import torch
    from tqdm import tqdm
    if threads > 0:
        torch.set_num_threads(threads)

    from stableplace.training.checkpoints import SampleSizes, TrainConfig
    from stableplace.training.loop import Trainer
    config = TrainConfig(stage=stage, variant=variant, preset=preset, epochs=epochs,
                         steps_per_epoch=steps_per_epoch, batch_size=batch_size,
                         learning_rate=learning_rate, checkpoint_every=checkpoint_every,
                         seed=seed, device=device,
                         sizes=SampleSizes(points=points, refined_share=refined_share,
                                           hull_share=hull_share,
                                           hull_balanced=hull_balanced),
                         init_from=str(init_from) if init_from else None)
    group = None
    if distributed:
        from stableplace.training.distributed import Distributed
        group = Distributed.from_environment(device)
    trainer = Trainer(config, [Path(d) for d in split_list(data)], out, group)
    bar = tqdm(total=epochs * steps_per_epoch, initial=0, disable=quiet or not trainer.is_main,
               unit="step", desc=f"{stage}/{variant}")

    def progress(step, total, loss):
        bar.n = step
        bar.set_postfix(loss=f"{loss:.4f}", refresh=False)
        bar.refresh()

    try:
        result = trainer.run(progress)
    finally:
        bar.close()
        if group is not None:
            group.close()
    if trainer.is_main:
        summary = ", ".join(f"{k} {v:.4g}" for k, v in result.items())
        typer.echo(f"validation: {summary}; weights in {out / 'model.pt'}")


# -- regrasp ------------------------------------------------------------------------------
PIECES_HELP = ("Concave parts as convex pieces in the simulator and in planning (the "
               "default; fingers may then go into a concavity), or as one convex hull.")
TILTS_HELP = ("When no plan through placements reaches the goal type, let the part go "
              "leaned on an edge of it, touching the table or a little above it, to fall "
              "onto it (the default), or do not.")


@app.command("regrasp")
def regrasp_command(
        source: Path = typer.Argument(..., help="Object-only cloud (.ply .pcd .npy .xyz, "
                                                "table frame), mesh (OBJ/STL/PLY) or URDF, "
                                                "or a catalog part category[:seed]."),
        out: Optional[Path] = typer.Option(None, "-o", "--out", help="plan.json (optional "
                                           "with --json)."),
        goal: str = typer.Option("flip", help="'flip' or a predicted placement type id."),
        execute: bool = typer.Option(False, help="Execute the plan in simulation."),
        gui: bool = typer.Option(False, help="Show the PyBullet GUI while executing."),
        placements: PlacementSource = typer.Option(
            "predicted", help="Plan with the predicted placement types or the true mesh's "
                              "(oracle)."),
        noises: int = typer.Option(1024, help="Orientations generated by G."),
        seed: int = typer.Option(0, help="Seed of observation, prediction and planning."),
        scale: float = typer.Option(1.0, help="Mesh scale (0.001 for millimetres); a "
                                              "catalog part's size factor."),
        report: Optional[Path] = typer.Option(None, help="Also write an HTML report here."),
        convex_pieces: bool = typer.Option(True, "--convex-pieces/--hull", help=PIECES_HELP),
        tilted_releases: bool = typer.Option(True, help=TILTS_HELP),
        segment: bool = _segment_option(),
        near: Optional[str] = _near_option(),
        base: Optional[str] = typer.Option(None, help="Robot base X,Y,Z,YAW (m, degrees) in "
                                                      "the input frame (default -0.5,0,0,0 "
                                                      "in the table frame)."),
        mesh: Optional[Path] = typer.Option(None, help="Cloud input: the true part's mesh, "
                                                       "to execute or plan with oracle "
                                                       "types."),
        mesh_pose: Optional[Path] = typer.Option(None, help="Cloud input: JSON pose of "
                                                            "--mesh at observation, in the "
                                                            "cloud's frame."),
        threads: int = _threads_option(),
        as_json: bool = typer.Option(False, "--json", help="Print the plan JSON.")):
    """Plan (and execute) a regrasp with the Panda from the object's observed cloud."""
    from stableplace.regrasp.run import regrasp_object
    base_values = None if base is None else _numbers(base, "X,Y,Z,YAW", "--base")
    near_point = None if near is None else _numbers(near, "X,Y,Z", "--near")
    if out is None and not as_json:
        raise StableplaceError("regrasp writes its plan to -o plan.json or prints it with "
                               "--json; give one of them")
    _check_positive(noises=noises)
    for path in (out, report):
        if path is not None:
            check_output_file(path, "-o" if path is out else "--report")
    doing = "predicting, planning" + (" and executing" if execute else "")
    with status(f"regrasp {source}: {doing}", quiet=as_json):
        data = regrasp_object(source, goal=goal, execute=execute, gui=gui,
                              placements=placements, noises=noises, seed=seed, scale=scale,
                              out=out, report=report, convex_pieces=convex_pieces,
                              tilted_releases=tilted_releases, base=base_values, mesh=mesh,
                              mesh_pose=mesh_pose, segment=segment, near=near_point,
                              threads=threads)
    if as_json:
        _print_json(data)
    else:
        typer.echo(data["summary"])


@app.command("evaluate-regrasp")
def evaluate_regrasp_command(
        objects: str = typer.Option("test", help="'test' (unseen test parts) or a comma "
                                    "list of category[:seed] and mesh/URDF files or "
                                    "folders."),
        per_category: int = typer.Option(2, help="Parts per test category."),
        tasks: int = typer.Option(1, help="Constrained flip tasks per object."),
        noises: int = typer.Option(1024, help="Orientations generated by G."),
        seed: int = typer.Option(0, help="Seed of the tasks."),
        scale: float = typer.Option(1.0, help="Every part this many times its catalog "
                                              "size (e.g. 2: 3D-printed models at 2:1); "
                                              "for meshes, their unit (0.001 for mm)."),
        placements: PlacementSource = typer.Option(
            "predicted", help="Plan with the predicted placement types or the true mesh's "
                              "(oracle)."),
        out: Optional[Path] = typer.Option(None, "-o", "--out", help="results.json "
                                           "(a rerun with the same settings resumes it)."),
        workers: int = _workers_option(),
        executor: ExecutorKind = _executor_option(),
        address: Optional[str] = _address_option(),
        convex_pieces: bool = typer.Option(True, "--convex-pieces/--hull", help=PIECES_HELP),
        tilted_releases: bool = typer.Option(True, help=TILTS_HELP),
        as_json: bool = typer.Option(False, "--json", help="Print the JSON.")):
    """Flip experiments: constrained tasks, predicted placements, executed in simulation."""
    from stableplace.regrasp.run import evaluate_regrasp
    _check_positive(noises=noises)
    if out is not None:
        check_output_file(out)
    data = evaluate_regrasp(objects, per_category=per_category, tasks=tasks, noises=noises,
                            seed=seed, out=out, executor=Executor(executor, workers, address),
                            scale=scale, placements=placements, convex_pieces=convex_pieces,
                            tilted_releases=tilted_releases)
    if as_json:
        _print_json(data)
    else:
        for r in data["records"]:
            verdict = "skip" if r["success"] is None else "ok" if r["success"] else "FAIL"
            typer.echo(f"{r['object']:<32} {verdict:<5} "
                       f"steps {r['steps']}  {r.get('time', 0):6.1f} s  {r['reason']}")
        s = data["summary"]
        lucky = s.get("successes_ended_by_tip", 0)
        tilted = s.get("successes_by_tilted_release", 0)
        typer.echo(f"success {s['successes']}/{s['tasks']}"
                   + (f" ({lucky} by a tip into the goal type)" if lucky else "")
                   + (f" ({tilted} by a tilted release)" if tilted else "")
                   + f", mean steps {s['mean_steps']}, mean time {s['mean_time_s']} s")


# -- demo ---------------------------------------------------------------------------------
@app.command("demo")
def demo(out: Path = typer.Option(Path("out/demo"), "-o", "--out", help="Output folder."),
         object_: str = typer.Option("t_nut", "--object", help="Catalog part category[:seed] "
                                                                "or mesh file."),
         seed: int = typer.Option(0, help="Seed of the initial placement and the noises."),
         noises: int = typer.Option(1024, help="Orientations generated by G."),
         quiet: bool = typer.Option(False, help="No progress bar.")):
    """The main job: observe a part, predict its placements, flip it with a Panda, report."""
    from stableplace.demo import run_demo
    _check_positive(noises=noises)
    check_output_folder(out)
    typer.echo(run_demo(out, object_, seed=seed, noises=noises, show_progress=not quiet))


INTERRUPTED = "interrupted; finished work is kept, rerun to resume"


def _terminated(signum, frame) -> None:
    raise KeyboardInterrupt


def main() -> None:
    # SIGTERM (a scheduler's or `kill`'s) ends a job like Ctrl-C: the finally blocks run,
    # worker processes are stopped, and the message says that finished work is kept.
    signal.signal(signal.SIGTERM, _terminated)
    try:
        # Not standalone: a usage error (a bad choice, a missing option) reaches the handler
        # below and is one line like every other error, not click's usage block.
        code = app(standalone_mode=False)
    except StableplaceError as exc:
        _fail(str(exc))
    except (KeyboardInterrupt, typer.Abort):
        typer.echo(INTERRUPTED, err=True)
        sys.exit(130)
    except typer.TyperException as exc:        # click's UsageError and BadParameter
        message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        # Typer validates typed values with pydantic, whose messages start so.
        _fail(f"{message.replace('Value error, ', '')} (see --help)")
    # Not standalone, typer returns exit codes: ctx.exit()'s, and 130 for a KeyboardInterrupt
    # inside a command (its finally blocks have run).
    if code == 130:
        typer.echo(INTERRUPTED, err=True)
    if isinstance(code, int) and code:
        sys.exit(code)


def _fail(message: str) -> None:
    """Print ``error: <message>`` (one line) and exit with status 2."""
    typer.echo(f"error: {' '.join(message.split())}", err=True)
    sys.exit(2)
