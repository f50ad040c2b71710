"""The scenarios shipped with the package: the paper's, usable anywhere by name.

``pursuit-nlp solve paper_fig4`` runs the shipped ``paper_fig4.yaml`` when there is no
file of that name where the command runs; ``pursuit-nlp examples`` lists them and
``pursuit-nlp examples DIR`` copies them into a folder to edit.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

import yaml

from .files import write_file
from .map_files import MAP_SUFFIXES

__all__ = ["copy_examples", "data_files", "example_path", "examples", "scenario_path"]


def examples() -> dict[str, str]:
    """The shipped scenarios: name (the file's stem) -> its description."""
    out = {}
    for entry in sorted(resources.files("pursuit_nlp").joinpath("scenarios").iterdir(), key=str):
        if entry.name.endswith(".yaml"):
            data = yaml.safe_load(entry.read_text())
            out[entry.name.removesuffix(".yaml")] = " ".join(
                str(data.get("description", "")).split()
            )
    return out


def example_path(name: str) -> Path:
    """The file of shipped scenario ``name`` (with or without ``.yaml``).

    Raises
    ------
    KeyError
        If no shipped scenario has that name.
    """
    stem = name.removesuffix(".yaml")
    if stem not in examples():
        raise KeyError(name)
    return Path(str(resources.files("pursuit_nlp").joinpath("scenarios", f"{stem}.yaml")))


def scenario_path(given: str | os.PathLike[str]) -> Path:
    """The scenario file a command means by ``given``: the file if it exists, else the
    shipped scenario of that name, else ``given`` as it is (the reader then says it is missing)."""
    path = Path(given)
    try:
        if path.exists() or path.parent != Path("."):
            return path
    except (
        OSError
    ):  # there but out of reach (a folder that may not be searched): the reader says so
        return path
    try:
        return example_path(path.name)
    except KeyError:
        return path


def data_files() -> list[Path]:
    """The files the shipped scenarios read beside them (their prior heat maps)."""
    folder = resources.files("pursuit_nlp").joinpath("scenarios")
    return sorted(
        Path(str(entry)) for entry in folder.iterdir() if entry.name.endswith(MAP_SUFFIXES)
    )


def copy_examples(folder: str | os.PathLike[str]) -> list[Path]:
    """Copy every shipped scenario, and the files they read, into ``folder`` (created if
    missing); returns the files.

    Raises
    ------
    FileExistsError
        If one of the files is there already (nothing is copied then).
    """
    out = Path(folder)
    targets = [(out / f"{name}.yaml", example_path(name)) for name in examples()]
    targets += [(out / path.name, path) for path in data_files()]
    for dest, _ in targets:
        if dest.exists():
            raise FileExistsError(17, "exists already", str(dest))
    out.mkdir(parents=True, exist_ok=True)
    return [write_file(dest, lambda f, src=src: f.write(src.read_bytes())) for dest, src in targets]
