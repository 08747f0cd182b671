"""The compiled C event-driven MD code (Smallenburg's EDMD, github.com/FSmallenburg/EDMD), timed on the gas the
collisions benchmark flies, so that a ratio to it comes from one run on one machine.

The code is not part of particle_sim: ``bench.collisions --c-code PATH`` takes the path of its ``Single/mdSingle.c``,
sets N, the packing fraction and a start from an FCC crystal in a copy, builds it with its Makefile's flags
(gcc -Ofast -funroll-loops -march=native) and counts its collisions against the wall clock from its second
report on (start-up excluded, as ``collisions_per_second`` leaves out the first frame).
"""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

CFLAGS = ('-Ofast', '-funroll-loops', '-march=native')
REPORT_INTERVAL = 0.1  # simulated time between the code's reports (its own units: sigma, mass and kT = 1)
REPORT = re.compile(r'Simtime: ([0-9.]+), Collisions: (\d+)')
SETTINGS = {  # what a copy of mdSingle.c sets, as the C declaration each replaces
    'maxtime': ('double maxtime = ', '1e9'),
    'writeinterval': ('double writeinterval = ', str(REPORT_INTERVAL)),
    'snapshotinterval': ('double snapshotinterval = ', str(REPORT_INTERVAL)),
    'initialconfig': ('int initialconfig = ', '1'),
    'makesnapshots': ('int makesnapshots = ', '0'),
}


def configured_source(text: str, packing: float, n: int, maxtime: float | None = None) -> str:
    """``text`` of mdSingle.c set to N particles at ``packing`` from an FCC crystal, reporting every
    REPORT_INTERVAL and running until stopped, or until ``maxtime`` (its simulated time) where given. N must be
    4 k^3 (the code's FCC start)."""
    k = round((n / 4) ** (1 / 3))
    if 4 * k ** 3 != n:
        raise ValueError(f'N = {n}: the C code starts from an FCC crystal of 4 k^3 particles')
    values = {name: value for name, (_, value) in SETTINGS.items()}
    values.update(packfrac=repr(packing), N=str(n))
    if maxtime is not None:
        values['maxtime'] = repr(float(maxtime))
    declarations = {name: declaration for name, (declaration, _) in SETTINGS.items()}
    declarations.update(packfrac='double packfrac = ', N='int N = ')
    for name, declaration in declarations.items():
        found = re.search(re.escape(declaration) + r'[^;]*;', text)
        if found is None:
            raise ValueError(f'{name}: no "{declaration}...;" in the C source (not EDMD\'s Single/mdSingle.c?)')
        text = f'{text[:found.start()]}{declaration}{values[name]};{text[found.end():]}'
    return text


def steady_rate(reports: list[tuple[float, int]]) -> float:
    """Collisions per wall second between the second and the last of (wall time, collisions so far) reports."""
    if len(reports) < 3:
        raise ValueError(f'{len(reports)} reports from the C code: too few to time it (at least 3)')
    (started, first), (ended, last) = reports[1], reports[-1]
    return (last - first) / (ended - started)


def build_c_code(source: Path, packing: float, n: int, folder: Path, maxtime: float | None = None,
                 extra_flags: tuple[str, ...] = ()) -> Path:
    """The C code from ``source`` set to the gas (``configured_source``) and built in ``folder`` (its flags, then
    ``extra_flags``): its program."""
    source = Path(source)
    if shutil.which('gcc') is None:
        raise RuntimeError('--c-code: gcc is not installed (Debian: apt install gcc)')
    for part in source.parent.glob('*.[ch]'):  # its header and the random generator it includes
        shutil.copy(part, folder)
    (folder / source.name).write_text(configured_source(source.read_text(), packing, n, maxtime))
    built = subprocess.run(['gcc', *CFLAGS, *extra_flags, source.name, '-o', 'md', '-lm'], cwd=folder,
                           capture_output=True, text=True)
    if built.returncode != 0:
        raise RuntimeError(f'--c-code {source}: gcc failed:\n{built.stderr.strip()}')
    return folder / 'md'


def c_code_rate(source: Path, packing: float, n: int, seconds: float) -> float:
    """The C code's collisions per second over about ``seconds`` of its steady run, built from ``source``."""
    with tempfile.TemporaryDirectory(prefix='edmd_') as folder:
        program = build_c_code(source, packing, n, Path(folder))
        reports: list[tuple[float, int]] = []
        with subprocess.Popen(['stdbuf', '-oL', str(program)], cwd=folder, stdout=subprocess.PIPE,
                              text=True) as run:
            assert run.stdout is not None
            for line in run.stdout:
                found = REPORT.match(line)
                if found:
                    reports.append((time.perf_counter(), int(found.group(2))))
                    if len(reports) >= 3 and reports[-1][0] - reports[1][0] >= seconds:
                        break
            run.kill()
    return steady_rate(reports)
