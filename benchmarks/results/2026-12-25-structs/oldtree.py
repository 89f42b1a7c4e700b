"""Run a script against the worktree's own asmwarp and kernels: drop the editable finder."""
import runpy, sys
sys.meta_path = [f for f in sys.meta_path if "editable" not in repr(f).lower() and "editable" not in getattr(f, "__module__", "").lower()]
script = sys.argv[1]
sys.argv = sys.argv[1:]
sys.path.insert(0, __import__("os").path.dirname(script))
runpy.run_path(script, run_name="__main__")
