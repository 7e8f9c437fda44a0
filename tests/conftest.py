import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
# the compiled engine's libraries: one fresh cache per test session (the build path is
# exercised, and the user's cache is left alone)
os.environ.setdefault("BXOPT_CACHE_DIR", tempfile.mkdtemp(prefix="bxopt-test-cache-"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
