"""SDD TrajNet/Y-Net split: ``sdd/trajnet-ynet-pixel/{train,test}/<scene>_<k>.txt``.

Tab-separated ``frame ped x y`` in pixels of the video's reference image, frame step 12 (2.5 Hz at
30 fps), every trajectory 20 steps (30 train files, 8,494 trajectories; 17 test files, 2,829).
``px``/``py`` are the values as written (``units = "px"``); ``x``/``y`` are metres through the same
per-video scale as :mod:`trajprep.readers.sdd` (H_SDD's version-A ``Ratio``, which is how the pixel
files were made from SocialVAE's metre files). Subsets ``train`` and ``test``; the scene image is the
video's ``sdd/reference/<scene>/video<k>/reference.jpg``. All agents are pedestrians (the split keeps
only those).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import polars as pl

from trajprep.errors import DataRootError, InputFormatError
from trajprep.readers.base import IngestOptions, SourceTables, existing_inputs, image_size, scene_row, scenes_frame, track_table
from trajprep.readers.sdd import FPS, load_scales, reference_image, scaled_metres, video_scale
from trajprep.readers.text import check_frame_grid, read_track_table

NAME = "sdd-trajnet"
# the IngestOptions fields this reader reads: only a change to these re-ingests it
OPTIONS = ('max_abs_coordinate', 'max_image_pixels')
BASE = Path("sdd") / "trajnet-ynet-pixel"
SUBSETS = ("train", "test")
FRAME_STEP = 12

_NAME = re.compile(r"(\w+)_(\d+)", re.ASCII)  # fullmatch: "$" would take a trailing newline


def split_files(data_root: Path) -> list[tuple[Path, str, int, str]]:
    """(path, scene, video, subset) of every split file, train then test, sorted by name."""
    base = data_root / BASE
    if not base.is_dir():
        raise DataRootError(f"{base}: missing (the TrajNet SDD split; see docs/data-layout.md)")
    found = []
    for subset in SUBSETS:
        for path in sorted((base / subset).glob("*.txt")):
            m = _NAME.fullmatch(path.stem)
            if not m:
                raise InputFormatError(path, None, path.name, "expected a file name '<scene>_<k>.txt'")
            found.append((path, m.group(1), int(m.group(2)), subset))
    if not found:
        raise DataRootError(f"{base}: no split files in train/ or test/")
    return found


def inputs(data_root: Path, options: IngestOptions) -> list[Path]:
    files = {data_root / "sdd" / "H_SDD.txt", data_root / "sdd" / "estimated_scales.yaml"}
    for path, scene, video, _ in split_files(data_root):
        files |= {path, reference_image(data_root, scene, video)}
    return existing_inputs(files)


def read(data_root: Path, options: IngestOptions) -> SourceTables:
    scales = load_scales(data_root)
    tracks: list[pl.DataFrame] = []
    scenes: list[dict[str, object]] = []
    for path, scene, video, subset in split_files(data_root):
        name = path.stem
        scale = video_scale(data_root, scales, scene, video)
        image = reference_image(data_root, scene, video)
        wh = image_size(image, options.max_image_pixels)
        frames, agents, pixels, lines = read_track_table(path, max_abs=options.max_abs_coordinate)
        # Every frame of every split file is a multiple of 12 (2.5 Hz of the 30 fps videos).
        check_frame_grid(path, frames, lines, FRAME_STEP, "the TrajNet split samples every 12 frames")
        metres = scaled_metres(path, pixels, lines, scale, options.max_abs_coordinate)
        tracks.append(
            track_table(dataset=NAME, scene=name, subset=subset, frames=frames, fps=FPS, agents=agents, metres=metres, pixels=pixels, lines=lines)
        )
        scenes.append(
            scene_row(
                dataset=NAME,
                scene=name,
                subset=subset,
                source_file=str(path.relative_to(data_root)),
                native_fps=FPS,
                frame_step=FRAME_STEP,
                units="px",
                homography=scale.homography(),
                image_path=str(image.relative_to(data_root)),
                image_group=name,
                image_wh=wh,
                rows=len(frames),
                agents=len(np.unique(agents)),
                metadata={**scale.metadata(), "video": f"{scene}/video{video}"},
            )
        )
    return SourceTables(pl.concat(tracks, how="vertical_relaxed"), scenes_frame(scenes))
