"""The documentation: a short front page, task pages, parameters that cannot drift."""

import os
from pathlib import Path
import re
import subprocess
import sys

from ik_node.params import PARAMETERS, parameters_page
import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / 'README.md'
DOCS = ROOT / 'docs'
#: Words that tell the history of a measurement, which belongs in bench/RESULTS.md (dated
#: runs) or git, not in the pages that say how to use the package.
RUN_HISTORY = ('the run before', 'runs before', 'before that', 'an earlier run', 'the last run',
               'this session', 'previous session', 'in this run', 'run to run', 'one run of')
#: A link to a file of the repository: a page, the changelog, a profile, an image.
LINK = r'\]\(((?:docs/|\.\./)?[\w./-]+\.(?:md|rst|xml|png))(?:#[\w-]+)?\)'
#: A shell block the suite runs: the line before its fence says so.
RUNNABLE = re.compile(r'<!-- runnable(?P<node>: node)? -->\n```sh\n(?P<body>.*?)```', re.S)


def _pages():
    return [README, *sorted(DOCS.glob('*.md'))]


def test_the_parameter_page_is_the_table_of_the_code():
    page = (DOCS / 'parameters.md').read_text()
    assert page == parameters_page()
    for spec in PARAMETERS:
        assert f'| `{spec.name}` |' in page, spec.name


def test_the_front_page_is_short_and_links_every_page():
    text = README.read_text()
    assert len(text.splitlines()) <= 300
    pages = sorted(path.name for path in DOCS.glob('*.md'))
    assert len(pages) >= 6
    for name in pages:
        assert f'(docs/{name})' in text, name
    for page in _pages():
        for target in re.findall(LINK, page.read_text()):
            assert (page.parent / target).resolve().exists(), (page.name, target)
    assert '## Two commands' in text and 'bash dev.sh node' in text and 'bash dev.sh test' in text


def test_no_page_tells_the_history_of_a_measurement():
    for page in _pages():
        text = page.read_text().lower()
        found = [words for words in RUN_HISTORY if words in text]
        assert not found, (page.name, found)


def test_the_changelog_names_the_version_being_built():
    changelog = (ROOT / 'CHANGELOG.rst').read_text()
    version = re.search(r'<version>([\d.]+)</version>', (ROOT / 'package.xml').read_text())[1]
    assert changelog.startswith('^^^') and 'Changelog for package ik_node' in changelog
    assert re.search(rf'^{re.escape(version)} \(\d{{4}}-\d\d-\d\d\)\n-+$', changelog, re.M)
    # setup.py reads package.xml's version: what it builds is what the changelog names.
    built = subprocess.run([sys.executable, 'setup.py', '--version'], cwd=ROOT, text=True,
                           capture_output=True, timeout=60)
    assert built.stdout.strip().splitlines()[-1] == version, built.stderr


def _blocks(node):
    return [(page.name, match['body']) for page in _pages()
            for match in RUNNABLE.finditer(page.read_text()) if bool(match['node']) == node]


def _run(body, cwd):
    bin_folder = Path(sys.executable).parent
    return subprocess.run(['bash', '-euo', 'pipefail', '-c', body], cwd=cwd, text=True,
                          capture_output=True, timeout=600,
                          env={**os.environ, 'PATH': f'{bin_folder}:{os.environ["PATH"]}'})


@pytest.mark.parametrize('page, body', _blocks(node=False))
def test_each_runnable_offline_block_runs(page, body):
    done = _run(body, ROOT)
    assert done.returncode == 0, (page, body, done.stdout[-2000:], done.stderr[-2000:])


def test_each_runnable_node_block_runs_against_a_started_node(start_node, ros_node):
    blocks = _blocks(node=True)
    assert blocks
    process, _ = start_node()
    for page, body in blocks:
        done = _run(body, ROOT)
        assert done.returncode == 0, (page, body, done.stdout[-2000:], done.stderr[-2000:])
    assert process.alive()


def test_both_commands_say_what_they_take():
    node = subprocess.run([str(Path(sys.executable).with_name('ik_node')), '--help'],
                          capture_output=True, text=True, timeout=60)
    assert node.returncode == 0 and node.stdout.startswith('usage: ros2 run ik_node ik_node')
    assert 'docs/parameters.md' in node.stdout
    offline = subprocess.run([sys.executable, '-m', 'ik_node', '--help'], capture_output=True,
                             text=True, timeout=60, cwd=ROOT)
    assert offline.returncode == 0 and 'docs/library.md' in offline.stdout
