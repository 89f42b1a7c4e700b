"""Run a script against a worktree's own asmwarp and kernels: the editable install's finder,
which maps ``asmwarp.kernels`` to this checkout's ``kernels/``, is dropped first.

    cd WORKTREE && PYTHONPATH=WORKTREE python3 oldtree.py SCRIPT [ARGS...]

(``WORKTREE/asmwarp/kernels`` must be a link to ``WORKTREE/kernels``.)
"""

import os
import runpy
import sys

sys.meta_path = [f for f in sys.meta_path
                 if "editable" not in repr(f).lower() and "editable" not in getattr(f, "__module__", "").lower()]
script = sys.argv[1]
sys.argv = sys.argv[1:]
sys.path.insert(0, os.path.dirname(script))
runpy.run_path(script, run_name="__main__")
