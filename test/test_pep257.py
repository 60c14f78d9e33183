"""ament_pep257 over the package's docstrings."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    main = pytest.importorskip('ament_pep257.main').main
    rc = main(argv=[str(ROOT / 'ik_node'), str(ROOT / 'test'), str(ROOT / 'bench')])
    assert rc == 0, 'Found code style errors / warnings'
