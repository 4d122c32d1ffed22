"""Figures of a recording: trajectories per phase (PNG), the swarm animated (GIF or MP4)."""

from __future__ import annotations

from pathlib import Path

from matplotlib import animation
from matplotlib.collections import LineCollection

from gcs.output.plots import plt, save
from gcs.recording.reader import Recording, Scene
from gcs.recording.summary import PhaseSpan
from protocol.errors import InputError

MAX_FRAMES = 150
FPS = 10


def scenes_by_phase(scenes: list[Scene], spans: list[PhaseSpan]) -> list[tuple[str, list[Scene]]]:
    """The scenes of each phase, a scene belonging to the last phase started before it (before
    the first phase: "start"; without phase events: one group "run")."""
    spans = _started(spans)
    if not spans:
        return [("run", scenes)] if scenes else []
    groups: list[tuple[str, list[Scene]]] = [("start", [])] + [(s.name, []) for s in spans]
    for scene in scenes:
        groups[_phase_index(spans, scene.time_ns) + 1][1].append(scene)
    return [(name, scenes) for name, scenes in groups if scenes]


def _started(spans: list[PhaseSpan]) -> list[PhaseSpan]:
    return [s for s in spans if s.start_ns is not None]


def _phase_index(spans: list[PhaseSpan], time_ns: int) -> int:
    """Index of the last span started at or before time_ns, -1 if none."""
    index = -1
    for i, span in enumerate(spans):
        if span.start_ns is not None and span.start_ns <= time_ns:
            index = i
    return index


def _require_scenes(recording: Recording) -> None:
    if not recording.scenes:
        raise InputError(f"{recording.path} has no scenes (in this window): nothing to draw")


def plot_phases(recording: Recording, spans: list[PhaseSpan], path: str | Path) -> None:
    """Each vehicle's trajectory, coloured by phase (spans: the whole recording's phases), with
    each phase's final goals."""
    _require_scenes(recording)
    figure, axes = plt.subplots(figsize=(7, 7))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    first = recording.scenes[0].positions
    axes.scatter(*zip(*first.values(), strict=True), s=14, color="black", label="start", zorder=3)
    before: dict = {}
    for k, (name, scenes) in enumerate(scenes_by_phase(recording.scenes, spans)):
        colour = colours[k % len(colours)]
        for system in scenes[-1].positions:
            track = [s.positions[system] for s in scenes if system in s.positions]
            track = ([before[system]] if system in before else []) + track
            axes.plot(*zip(*track, strict=True), color=colour, lw=0.8)
        goals = scenes[-1].goals.values()
        label = f"{k + 1}. {name}"
        if goals:
            axes.scatter(*zip(*goals, strict=True), marker="x", s=30, color=colour, label=label)
        before = scenes[-1].positions
    _mark_faults(axes, recording)
    axes.set_aspect("equal")
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.set_title(f"{Path(recording.path).name}: trajectories per phase (x: final goals)")
    axes.legend(loc="best", fontsize=8)
    save(figure, path)


FAULT_MARKS = {"vehicle_lost": ("X", "red", "lost"), "vehicle_admitted": ("P", "green", "admitted")}


def _mark_faults(axes, recording: Recording) -> None:
    """Where each vehicle was lost or admitted: at its position in the scene before the event."""
    for kind, (marker, colour, label) in FAULT_MARKS.items():
        points = []
        for event in recording.events:
            scene = _scene_before(recording.scenes, event.time_ns)
            vehicle = event.data.get("vehicle")
            if event.kind == kind and scene is not None and vehicle in scene.positions:
                points.append(scene.positions[vehicle])
        if points:
            xy = zip(*points, strict=True)
            axes.scatter(*xy, marker=marker, s=90, color=colour, label=label, zorder=4)


def _scene_before(scenes: list[Scene], time_ns: int) -> Scene | None:
    """The last scene at or before time_ns (else the first)."""
    before = [s for s in scenes if s.time_ns <= time_ns]
    return before[-1] if before else (scenes[0] if scenes else None)


def _writer(path: Path) -> animation.AbstractMovieWriter:
    suffix = path.suffix.lower()
    if suffix == ".gif":
        return animation.PillowWriter(fps=FPS)
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise InputError("an .mp4 needs ffmpeg, which is not installed: use a .gif")
        return animation.FFMpegWriter(fps=FPS)
    raise InputError(f"--animate writes .gif or .mp4, not {path.name!r}")


def _limits(scenes: list[Scene]) -> tuple[tuple[float, float], tuple[float, float]]:
    points = [
        p for s in scenes for group in (s.positions.values(), s.goals.values()) for p in group
    ]
    points += [p for s in scenes for p in s.slots]
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    margin = 0.05 * max(max(xs) - min(xs), max(ys) - min(ys), 1.0)
    return (min(xs) - margin, max(xs) + margin), (min(ys) - margin, max(ys) + margin)


def animate(recording: Recording, spans: list[PhaseSpan], path: str | Path) -> int:
    """One frame per scene (at most MAX_FRAMES, evenly spread): vehicles with their system ids,
    goals, slots, assignment lines (grey) and reference lines (orange), the phase (of spans) in
    the title. Returns the frame count."""
    _require_scenes(recording)
    path = Path(path)
    writer = _writer(path)
    step = max(1, -(-len(recording.scenes) // MAX_FRAMES))
    scenes = recording.scenes[::step]
    spans = _started(spans)
    figure, axes = plt.subplots(figsize=(6, 6.6))
    figure.subplots_adjust(bottom=0.16)
    (low_x, high_x), (low_y, high_y) = _limits(scenes)
    axes.set_xlim(low_x, high_x)
    axes.set_ylim(low_y, high_y)
    axes.set_aspect("equal")
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    slots = axes.scatter([], [], s=60, facecolors="none", edgecolors="0.6", label="slots")
    goals = axes.scatter([], [], s=30, marker="x", color="tab:green", label="goals")
    vehicles = axes.scatter([], [], s=25, color="tab:blue", label="vehicles", zorder=3)
    assignment = axes.add_collection(LineCollection([], colors="0.7", linewidths=0.8))
    references = axes.add_collection(
        LineCollection([], colors="tab:orange", linewidths=1.2, linestyles="dashed")
    )
    axes.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=8)
    labels: list = []
    try:
        with writer.saving(figure, str(path), dpi=90):
            for scene in scenes:
                for label in labels:
                    label.remove()
                labels = _draw(axes, scene, slots, goals, vehicles, assignment, references)
                index = _phase_index(spans, scene.time_ns)
                phase = spans[index].name if index >= 0 else "-"
                seconds = (scene.time_ns - recording.start_ns) / 1e9
                axes.set_title(f"t = {seconds:.2f} s, phase: {phase}")
                writer.grab_frame()
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror}") from None
    finally:
        plt.close(figure)
    return len(scenes)


def _draw(axes, scene: Scene, slots, goals, vehicles, assignment, references) -> list:
    positions = scene.positions
    slots.set_offsets(list(scene.slots) or [(float("nan"), float("nan"))])
    goals.set_offsets(list(scene.goals.values()) or [(float("nan"), float("nan"))])
    vehicles.set_offsets(list(positions.values()) or [(float("nan"), float("nan"))])
    assignment.set_segments([(positions[s], g) for s, g in scene.goals.items() if s in positions])
    references.set_segments(
        [
            (positions[s], positions[r])
            for s, r in scene.references.items()
            if s in positions and r in positions
        ]
    )
    return [
        axes.annotate(str(s), p, textcoords="offset points", xytext=(3, 3), fontsize=7)
        for s, p in positions.items()
    ]
