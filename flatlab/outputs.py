"""The files of ``flatlab simulate --out``: trajectories, summary.json, figures, animation.

Written into a staging folder and moved into the output folder as one set
(:class:`OutputStage`): the folder is as before or complete, and only files flatlab wrote
there itself (its own record, :data:`RECORD_NAME`, with their SHA-256) are ever replaced.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .run import summary
from .simulate import FormationResult

__all__ = [
    "OUTPUT_NAMES",
    "CSV_MAX_ROBOTS",
    "OutputError",
    "OutputStage",
    "RECORD_NAME",
    "netcdf_available",
    "strict_json",
    "write_files",
    "write_outputs",
]

#: Files ``--out`` may write; a new run into the same folder removes the previous run's ones.
OUTPUT_NAMES = frozenset({
    "trajectories.csv", "trajectories.npz", "trajectories.nc", "summary.json", "paths.png",
    "tracking_errors.png", "formation_errors.png", "monte_carlo.png", "formation.gif",
    "formation.mp4",
})
#: Runs of up to this many robots write ``trajectories.csv``; larger ones ``trajectories.npz``.
CSV_MAX_ROBOTS = 100



def strict_json(doc):
    """``(doc, paths)``: ``doc`` with every non-finite float replaced by ``None``.

    ``paths`` lists where (``robots[1].max_tracking_error``), so the document
    can carry a flag; ``json.dumps(doc, allow_nan=False)`` then always works.

    Parameters
    ----------
    doc : object
        A JSON-like document: dicts, lists, tuples, numbers (numpy scalars
        included), strings, ``None``.

    Returns
    -------
    doc : object
        A copy with tuples as lists, numpy scalars as Python numbers and every
        NaN or infinity as ``None``.
    paths : list of str
        The locations of the replaced values, in document order.
    """
    paths: list[str] = []

    def clean(value, path):
        if isinstance(value, dict):
            return {k: clean(v, f"{path}.{k}" if path else str(k)) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v, f"{path}[{i}]") for i, v in enumerate(value)]
        if isinstance(value, float | np.floating) and not np.isfinite(value):
            paths.append(path)
            return None
        if isinstance(value, np.floating):
            return float(value)
        if isinstance(value, np.integer):
            return int(value)
        return value

    return clean(doc, ""), paths


_COLUMNS = [
    ("x", "m"), ("y", "m"), ("theta", "rad"), ("v", "m/s"), ("x_ref", "m"), ("y_ref", "m"),
    ("e_x", "m"), ("e_y", "m"), ("u_bar", "m/s^2"), ("omega", "rad/s"),
    ("wheel_right", "rad/s"), ("wheel_left", "rad/s"), ("distance_error", "m"),
    ("bearing_error", "rad"), ("guard", "0/1"),
]


#: With an estimator: the pose the law ran on and, with the EKF, its NEES (NaN without).
_ESTIMATE_COLUMNS = [("x_est", "m"), ("y_est", "m"), ("theta_est", "rad"), ("nees", "1")]


def _fields(result: FormationResult) -> list[tuple[str, str]]:
    """The trajectory table's fields ``(name, unit)`` of ``result``."""
    return _COLUMNS + (_ESTIMATE_COLUMNS if result.estimate is not None else [])


def _columns(result: FormationResult, sl=slice(None)) -> list[np.ndarray]:
    extra = []
    if result.estimate is not None:
        est = result.estimate[sl]
        nees = (np.full(est.shape[:-1], np.nan) if result.nees is None else result.nees[sl])
        extra = [est[..., 0], est[..., 1], est[..., 2], nees]
    return [result.state[sl, :, 0], result.state[sl, :, 1], result.state[sl, :, 2],
            result.state[sl, :, 3], result.reference[sl, :, 0, 0], result.reference[sl, :, 1, 0],
            result.error[sl, :, 0], result.error[sl, :, 1], result.inputs[sl, :, 0],
            result.inputs[sl, :, 1], result.wheel_speeds[sl, :, 0],
            result.wheel_speeds[sl, :, 1], result.distance_error[sl],
            result.bearing_error[sl], result.guarded[sl].astype(float)] + extra


def _table(result: FormationResult) -> tuple[list[str], np.ndarray]:
    data = np.stack(_columns(result), axis=-1)  # (n, robots, columns)
    header = ["t [s]"] + [f"{name}.{c} [{u}]" for name in result.names
                          for c, u in _fields(result)]
    return header, np.concatenate([result.t[:, None], data.reshape(len(result.t), -1)], axis=1)


def _write_csv(result: FormationResult, path: Path, block: int = 1000) -> None:
    """The trajectory table, written a block of rows at a time (bounded memory)."""
    header = ["t [s]"] + [f"{name}.{c} [{u}]" for name in result.names
                          for c, u in _fields(result)]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for lo in range(0, len(result.t), block):
            sl = slice(lo, lo + block)
            data = np.stack(_columns(result, sl), axis=-1)
            rows = np.concatenate([result.t[sl, None], data.reshape(data.shape[0], -1)], axis=1)
            w.writerows(np.round(rows, 9).tolist())


def _write_npz(result: FormationResult, path: Path) -> None:
    """All recorded arrays of a large run (``names`` gives the robot axis)."""
    fields = _fields(result)
    arrays = {c: col for (c, _), col in zip(fields, _columns(result), strict=True)}
    units = np.array([f"{c} [{u}]" for c, u in fields])
    np.savez(path, t=result.t, names=np.array(result.names), units=units, **arrays)


def netcdf_available() -> bool:
    """Whether ``trajectories.nc`` can be written (h5netcdf installed: ``flatlab[netcdf]``).

    Returns
    -------
    bool
    """
    try:
        import h5netcdf  # noqa: F401
        import h5py  # noqa: F401  (h5netcdf's backend)
    except ImportError:
        return False
    return True


def _write_netcdf(result: FormationResult, path: Path) -> None:
    """The trajectory table as one netCDF-4 array ``trajectories(time, robot, field)``.

    Coordinates: ``time`` (s), ``robot`` (names), ``field`` (the CSV's column names) with
    their ``unit``; written through h5netcdf, read by xarray, netCDF4 or h5py. Written a
    block of samples at a time (bounded memory).
    """
    import h5netcdf
    import h5py

    text = h5py.string_dtype("utf-8")
    n, R = len(result.t), len(result.names)
    fields = _fields(result)
    with h5netcdf.File(path, "w") as f:
        f.dimensions = {"time": n, "robot": R, "field": len(fields)}
        f.attrs["title"] = "flatlab trajectories"
        f.attrs["source"] = "flatlab simulate"
        t = f.create_variable("time", ("time",), float, data=result.t)
        t.attrs["units"] = "s"
        f.create_variable("robot", ("robot",), text, data=np.array(result.names, dtype=object))
        f.create_variable("field", ("field",), text,
                          data=np.array([c for c, _ in fields], dtype=object))
        f.create_variable("unit", ("field",), text,
                          data=np.array([u for _, u in fields], dtype=object))
        parent = f.create_variable("parent", ("robot",), np.int64, data=result.parent)
        parent.attrs["description"] = "index of the robot followed, -1 for the leader"
        var = f.create_variable("trajectories", ("time", "robot", "field"), float,
                                chunks=(max(1, min(n, (1 << 17) // max(R, 1))), R,
                                        len(fields)))
        var.attrs["description"] = "every field of every robot at the recorded samples"
        block = max(1, (1 << 22) // max(1, R * len(fields)))
        for lo in range(0, n, block):
            sl = slice(lo, lo + block)
            var[sl] = np.stack(_columns(result, sl), axis=-1)


def write_files(sc, result: FormationResult, folder: str | os.PathLike, mc=None,
                doc: dict | None = None, *, animate: bool = False) -> list[str]:
    """Write the output set of a run into ``folder``; returns the file names.

    ``trajectories.csv`` (runs of up to :data:`CSV_MAX_ROBOTS` robots) or, for larger
    runs, ``trajectories.nc`` (netCDF-4, :func:`netcdf_available`) or, without h5netcdf,
    ``trajectories.npz``, ``summary.json`` (``doc``, default
    :func:`summary`, with the list of files), ``paths.png``,
    ``tracking_errors.png``, ``formation_errors.png`` (with followers) and, for
    a Monte Carlo scenario, ``monte_carlo.png`` (histograms over the trials).
    With ``animate``, also ``formation.gif``
    (:func:`flatlab.plotting.animation.animate_formation`).

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).
    result : FormationResult
        The scenario's run.
    folder : str or os.PathLike
        An existing folder; files of the same names are overwritten.
    mc : flatlab.robust.MonteCarloResult, optional
        The scenario's sweep, if one was run.
    doc : dict, optional
        The ``summary.json`` document (default: :func:`summary`); a ``"files"``
        list is added and non-finite values become ``null``.
    animate : bool
        Also write ``formation.gif``.

    Returns
    -------
    list of str
        The names of the files written, sorted.
    """
    import matplotlib

    matplotlib.use("Agg")
    from .plotting import (
        plot_formation_errors,
        plot_paths,
        plot_tracking_errors,
        save_figure,
        style,
    )

    folder = Path(folder)
    names = []
    if len(result.names) <= CSV_MAX_ROBOTS:
        _write_csv(result, folder / "trajectories.csv")
        names.append("trajectories.csv")
    elif netcdf_available():
        _write_netcdf(result, folder / "trajectories.nc")
        names.append("trajectories.nc")
    else:  # without the netcdf extra: numpy's own format (the CLI says how to get netCDF)
        _write_npz(result, folder / "trajectories.npz")
        names.append("trajectories.npz")
    style()
    label = sc.name or Path(sc.source).stem
    if len(result.names) > FIGURE_MAX_LINES:
        figures = _crowd_figures(result, label)
    else:
        figures = [("paths.png", lambda: plot_paths(result, title=f"Paths ({label})")),
                   ("tracking_errors.png", lambda: plot_tracking_errors(result))]
        if len(result.names) > 1:
            figures.append(("formation_errors.png", lambda: plot_formation_errors(result)))
    if mc is not None:
        from .plotting.montecarlo import plot_monte_carlo

        title = f"{sc.name or Path(sc.source).stem}: {mc.trials} Monte Carlo trials"
        figures.append(("monte_carlo.png", lambda: plot_monte_carlo(
            mc, tolerance=sc.monte_carlo.tolerance, title=title)))
    for name, draw in figures:
        save_figure(draw(), folder / name)
        names.append(name)
    if animate:
        from .plotting.animation import GIF_FPS, animate_formation, gif_timing, save_gif

        # real time where it fits GIF_MAX_FRAMES (else faster, said in the title), and at the
        # width of the other figures (800 px)
        frames, speedup = gif_timing(float(result.t[-1] - result.t[0]), len(result.names))
        pace = "real time" if speedup == 1.0 else f"played {speedup:.3g}x faster"
        save_gif(animate_formation(result, title=f"Formation ({label}), {pace}", frames=frames,
                                   fps=GIF_FPS, figsize=(8.0, 5.4), dpi=100),
                 folder / "formation.gif")
        names.append("formation.gif")
    names.append("summary.json")
    doc = summary(sc, result, mc) if doc is None else doc
    doc, _ = strict_json({**doc, "files": sorted(names)})
    (folder / "summary.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return sorted(names)


#: Above this many robots the --out figures show the spread over the robots, not one line each.
FIGURE_MAX_LINES = 30


def _crowd_figures(result: FormationResult, label: str):
    """Figures of a large formation: every path in one LineCollection, errors as bands.

    One line (and legend entry) per robot is unreadable, and slow to lay out,
    beyond a few dozen robots; the bands give the median, 95th percentile and
    largest value over the robots at every time.
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    step = max(1, len(result.t) // 400)  # at most ~400 points per path
    t = result.t[::step]

    def paths():
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        X = result.state[::step, :, :2]
        ref = result.reference[::step, :, :, 0]
        ax.add_collection(LineCollection(np.moveaxis(ref, 1, 0), colors="0.6", linewidths=0.5,
                                         linestyles="--", label="references"))
        ax.add_collection(LineCollection(np.moveaxis(X, 1, 0), colors="C0", linewidths=0.6,
                                         alpha=0.6, label="robots"))
        ax.plot(X[0, :, 0], X[0, :, 1], "o", color="C0", ms=1.5, label="start")
        ax.plot(X[0, 0, 0], X[0, 0, 1], "*", color="C3", ms=9, label="leader start")
        ax.autoscale()
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"Paths of {len(result.names)} robots ({label})")
        ax.legend(fontsize=8)
        return fig

    def bands(series, ylabels, title, robots):
        fig, axes = plt.subplots(1, len(series), figsize=(9, 3.5), sharex=True)
        for ax, y, ylabel in zip(np.atleast_1d(axes), series, ylabels, strict=True):
            a = np.abs(y[::step][:, robots])
            with np.errstate(invalid="ignore"):
                p50, p95, mx = np.percentile(a, [50, 95, 100], axis=1)
            ax.fill_between(t, p50, p95, color="C0", alpha=0.3, label="median to p95")
            ax.plot(t, p50, color="C0", label="median")
            ax.plot(t, mx, color="C3", lw=0.8, label="max")
            ax.set_yscale("symlog", linthresh=1e-6)
            ax.set_xlabel("t (s)")
            ax.set_ylabel(ylabel)
        np.atleast_1d(axes)[0].legend(fontsize=8)
        fig.suptitle(f"{title}, spread over {len(robots)} robots")
        fig.tight_layout()
        return fig

    every = np.arange(len(result.names))
    followers = every[1:]
    figures = [
        ("paths.png", paths),
        ("tracking_errors.png", lambda: bands(
            [result.error[..., 0], result.error[..., 1]],
            ["$|e_1| = |x^d - x|$ (m)", "$|e_2| = |y^d - y|$ (m)"], "Tracking errors", every)),
        ("formation_errors.png", lambda: bands(
            [result.distance_error, result.bearing_error],
            [r"$|l - l^{ref}|$ (m)", r"$|\phi - \phi^{ref}|$ (rad)"], "Formation errors",
            followers)),
    ]
    return figures


class OutputError(OSError):
    """``--out`` cannot be used: names the folder and why (one line).

    Parameters
    ----------
    *args
        As for :class:`OSError`; in flatlab one argument, the message.
    **kwargs
        As for :class:`OSError` (none are used).
    """


@contextlib.contextmanager
def _signals_held():
    """Defer SIGINT and SIGTERM to the end of the block (then delivered) where possible.

    The Python handlers are swapped for one that only notes the signal, and the notes are
    raised again (:func:`signal.raise_signal`) once the old handlers are back. Blocking
    the signals with ``pthread_sigmask`` alone is not enough: the mask is the calling
    thread's, and with another thread running (numpy's BLAS, numba's workers) the kernel
    delivers the signal there and the main thread runs the handler inside the block.
    Outside the main thread (where handlers cannot be set) the signals are only masked.
    """
    import signal

    held = (signal.SIGINT, signal.SIGTERM)
    noted: list[int] = []
    try:
        old = {s: signal.signal(s, lambda signum, frame: noted.append(signum)) for s in held}
    except ValueError:  # not the main thread
        old = None
    mask = (signal.pthread_sigmask(signal.SIG_BLOCK, set(held))
            if old is None and hasattr(signal, "pthread_sigmask") else None)
    try:
        yield
    finally:
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        if old is not None:
            for s, h in old.items():
                signal.signal(s, h if h is not None else signal.SIG_DFL)
            for s in dict.fromkeys(noted):
                signal.raise_signal(s)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: flatlab's own record, inside an output folder, of the files it wrote there (name -> SHA-256).
RECORD_NAME = ".flatlab_outputs.json"


def _digest(path: Path) -> str | None:
    """SHA-256 of a regular file's bytes; ``None`` for a folder, a link or a missing file."""
    try:
        if path.is_symlink() or not path.is_file():
            return None
        with open(path, "rb") as f:
            return hashlib.file_digest(f, "sha256").hexdigest()
    except OSError:
        return None


class OutputStage:
    """A temporary folder beside ``out`` that becomes ``out``'s output set in one step.

    Created before the run (so a bad ``--out`` fails before any work), filled
    with :func:`write_files`, then :meth:`commit` moves the files in: a new
    folder is renamed into place; an existing one loses the previous run's
    outputs and gains the new ones, other files untouched.

    flatlab deletes or replaces only files it wrote there itself: each commit
    leaves a record, ``.flatlab_outputs.json``, of the names it wrote with the
    SHA-256 of their bytes, and a file counts as flatlab's only while its bytes
    still match that record. A file of one of :data:`OUTPUT_NAMES` that is not
    (a user's own ``summary.json``, a folder of that name, an output changed
    since) makes the stage refuse the folder before the run, and again at
    commit time before anything is moved; ``summary.json``'s ``"files"`` list
    is informative and never decides what is deleted. :meth:`cleanup` (also on
    errors and signals) removes the temporary folder and any parent folders
    created for it. Usable as a context manager.

    Parameters
    ----------
    out : str or os.PathLike
        The output folder; it may exist (as a folder) or not, with missing
        parent folders created.

    Raises
    ------
    OutputError
        If ``out`` is empty, exists and is not a folder, holds a file of an
        output's name that flatlab did not write, or its parent cannot be
        written.
    """

    def __init__(self, out: str | os.PathLike):
        text = os.fspath(out)
        if not str(text).strip():
            raise OutputError("--out: must name a folder, got an empty string")
        self.out = Path(out)
        if self.out.exists() and not self.out.is_dir():
            raise OutputError(f"--out {self.out}: exists and is not a folder")
        self._check_foreign(OUTPUT_NAMES)
        self._created: list[Path] = []
        parent = self.out.absolute().parent
        missing = []
        while not parent.exists():
            missing.append(parent)
            parent = parent.parent
        try:
            for p in reversed(missing):
                p.mkdir()
                self._created.append(p)
            self.tmp = Path(tempfile.mkdtemp(prefix=".flatlab-", dir=self.out.absolute().parent))
        except OSError as exc:
            self._remove_created()
            raise OutputError(f"--out {self.out}: cannot write: {exc.strerror or exc}") from None
        self.committed = False

    def __enter__(self) -> OutputStage:
        return self

    def __exit__(self, *exc) -> None:
        self.cleanup()

    def _record(self) -> dict[str, str]:
        """The names flatlab wrote into ``out`` with their digests (empty if unreadable)."""
        try:
            rec = json.loads((self.out / RECORD_NAME).read_text(encoding="utf-8"))
        except (OSError, ValueError, UnicodeDecodeError):
            return {}
        files = rec.get("files") if isinstance(rec, dict) else None
        if not isinstance(files, dict):
            return {}
        return {n: d for n, d in files.items()
                if isinstance(n, str) and isinstance(d, str) and n == Path(n).name}

    def _owned(self) -> set[str]:
        """The recorded names whose files in ``out`` still hold the bytes flatlab wrote."""
        return {n for n, d in self._record().items() if _digest(self.out / n) == d}

    def _check_foreign(self, names) -> None:
        """Refuse ``out`` if one of ``names`` (or the record) is there and is not flatlab's."""
        if not self.out.is_dir():
            return
        record = self.out / RECORD_NAME
        if record.is_symlink() or (record.exists() and not record.is_file()):
            raise OutputError(f"--out {self.out}: {RECORD_NAME} is not flatlab's record file; "
                              "move it away or choose another folder")
        owned = self._owned()
        for name in sorted(set(names) - owned):
            target = self.out / name
            if target.exists() or target.is_symlink():
                raise OutputError(
                    f"--out {self.out}: {name} was not written there by flatlab (or was changed "
                    "since); flatlab replaces only its own outputs: move it away or choose "
                    "another folder")

    def commit(self) -> list[Path]:
        """Move the staged files into ``out`` as one set; returns their paths there."""
        names = sorted(p.name for p in self.tmp.iterdir() if p.name != RECORD_NAME)
        digests = {n: _digest(self.tmp / n) for n in names}
        record = json.dumps({"written_by": "flatlab", "files": digests}, indent=1) + "\n"
        (self.tmp / RECORD_NAME).write_text(record, encoding="utf-8")
        with _signals_held():
            try:
                if not self.out.exists():
                    os.chmod(self.tmp, 0o777 & ~_umask())
                    os.rename(self.tmp, self.out)
                else:
                    self._check_foreign(set(OUTPUT_NAMES) | set(names))
                    for name in sorted(self._owned() - set(names)):
                        (self.out / name).unlink()
                    for name in [*names, RECORD_NAME]:  # the record last: it lists the set
                        os.replace(self.tmp / name, self.out / name)
                self.committed = True
            except OSError as exc:
                raise OutputError(f"--out {self.out}: cannot write: {exc.strerror or exc}"
                                  ) from None
        return [self.out / n for n in names]

    def _remove_created(self) -> None:
        for p in reversed(self._created):
            try:
                p.rmdir()
            except OSError:
                break
        self._created = []

    def cleanup(self) -> None:
        """Remove the temporary folder (and, unless committed, the parents made for it)."""
        with _signals_held():
            shutil.rmtree(self.tmp, ignore_errors=True)
            if not self.committed:
                self._remove_created()


def write_outputs(sc, result: FormationResult, out_dir: str | os.PathLike, mc=None, *,
                  animate: bool = False) -> list[Path]:
    """Write the output set of :func:`write_files` into ``out_dir`` as one set.

    Everything is written to a temporary folder beside ``out_dir`` first and
    moved in only when complete (:class:`OutputStage`), so a failure leaves
    nothing half-written, and a previous run's outputs there are replaced.

    Parameters
    ----------
    sc : flatlab.scenario.Scenario
        A loaded scenario (:func:`flatlab.scenario.load_scenario`).
    result : FormationResult
        The scenario's run.
    out_dir : str or os.PathLike
        The output folder (created if missing).
    mc : flatlab.robust.MonteCarloResult, optional
        The scenario's sweep, if one was run.
    animate : bool
        Also write ``formation.gif``.

    Returns
    -------
    list of Path
        The paths of the files in ``out_dir``, sorted by name.

    Raises
    ------
    OutputError
        If ``out_dir`` cannot be used or written.
    """
    with OutputStage(out_dir) as stage:
        write_files(sc, result, stage.tmp, mc, animate=animate)
        return stage.commit()
