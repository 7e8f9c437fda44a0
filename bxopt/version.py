"""The package version (one place; ``bxopt.__version__`` and run manifests read it)."""

VERSION = "0.1.0"
