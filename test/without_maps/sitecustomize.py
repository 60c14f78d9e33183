"""
Make the maps' extras impossible to import, as on a machine installed without them.

A test puts this folder on PYTHONPATH; Python imports ``sitecustomize`` at start-up, so
every process it starts (the node's console script too) runs without h5py, matplotlib
and Dask.
"""

import sys

_HIDDEN = ('h5py', 'matplotlib', 'dask', 'distributed')


class _Hide:
    """A meta path finder that refuses the hidden packages."""

    def find_spec(self, name, path=None, target=None):
        """Refuse a hidden package and its submodules; leave the rest to others."""
        if name.split('.')[0] in _HIDDEN:
            raise ModuleNotFoundError(f"No module named '{name}' (hidden by the test)",
                                      name=name)
        return None


sys.meta_path.insert(0, _Hide())
