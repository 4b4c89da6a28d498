"""A plug-in that does not load: its dependency is not installed."""

raise ImportError("sigmascope_broken_plugin needs the package torch-es, which is not installed")
