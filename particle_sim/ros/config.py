"""Where the shipped scenes and schedules are: the installed package's share folder first, then the source tree's.
A name (``fountain``) or a path names a file; the nodes, the demo and the benchmarks look files up here."""
from __future__ import annotations

from pathlib import Path


def config_directories(kind: str) -> list[Path]:
    """share/particle_sim/config/<kind>/ of the installed package first (ament index), then the source tree's."""
    folders = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            folders.append(Path(get_package_share_directory('particle_sim')) / 'config' / kind)
        except (PackageNotFoundError, OSError):  # not installed, or no AMENT_PREFIX_PATH at all
            pass
    except ImportError:
        pass
    folders.append(Path(__file__).resolve().parents[2] / 'config' / kind)
    return [f for f in folders if f.is_dir()]


def config_names(kind: str) -> list[str]:
    return sorted({p.stem for folder in config_directories(kind) for p in folder.glob('*.yaml')})


def resolve_config(kind: str, name_or_path: str) -> Path:
    """A file from a path, or from a name (with or without .yaml) in the installed config/<kind>/ folders."""
    path = Path(name_or_path).expanduser()
    if path.is_file():
        return path
    stem = name_or_path.removesuffix('.yaml')
    for folder in config_directories(kind):
        if (folder / f'{stem}.yaml').is_file():
            return folder / f'{stem}.yaml'
    raise FileNotFoundError(f"{kind[:-1]} '{name_or_path}': no such file, and not one of the installed {kind} "
                            f"({', '.join(config_names(kind))})")


def resolve_scene(name_or_path: str) -> Path:
    return resolve_config('scenes', name_or_path)
