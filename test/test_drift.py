"""The docs against the code: every command the README and docs/ name exists, and no process words remain."""
import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]
TEXT = {page.name: page.read_text() for page in PAGES}


def named(pattern: str) -> set:
    """What ``pattern`` captures on every page (lowercase names: NAME, FILE are placeholders)."""
    return {name for text in TEXT.values() for name in re.findall(pattern, text, re.MULTILINE)}


MODULES = r'python -m (particle_sim(?:\.[a-z_]+)*)'
VENV_COMMANDS = r'\.venv/bin/([a-z][\w-]*)'
MAKE_TARGETS = r'(?:`|^)make ([a-z][\w-]*)'  # in code: `make test`, or a line of a shell block


def test_the_pages_name_commands_at_all():  # the patterns below would pass vacuously if they matched nothing
    assert len(named(MODULES)) >= 5 and len(named(VENV_COMMANDS)) >= 5 and len(named(MAKE_TARGETS)) >= 4


@pytest.mark.parametrize('module', sorted(named(MODULES)))
def test_every_module_named_with_python_m_exists(module):
    assert importlib.util.find_spec(module) is not None, module


@pytest.mark.parametrize('command', sorted(named(VENV_COMMANDS)))
def test_every_venv_command_named_exists(command):
    assert (Path(sys.executable).parent / command).exists(), command


def test_every_make_target_named_exists():
    targets = set(re.findall(r'^([a-z][\w-]*):', (ROOT / 'Makefile').read_text(), re.MULTILINE))
    missing = named(MAKE_TARGETS) - targets
    assert not missing, sorted(missing)


def test_no_words_of_how_the_project_was_made():
    sys.path.insert(0, str(ROOT / 'tools'))
    try:
        from check_words import hits, tracked
    finally:
        sys.path.pop(0)
    assert not hits(tracked()), hits(tracked())


def test_every_pre_commit_hook_runs_a_tool_that_exists():
    import yaml

    hooks = [hook for repo in yaml.safe_load((ROOT / '.pre-commit-config.yaml').read_text())['repos']
             for hook in repo['hooks']]
    assert {hook['id'] for hook in hooks} == {'ruff', 'mypy', 'process-words'}
    for hook in hooks:
        tool = hook['entry'].split()[0]
        assert (ROOT / tool).exists() or (Path(sys.executable).parent / Path(tool).name).exists(), tool
