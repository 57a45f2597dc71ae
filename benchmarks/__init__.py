"""nmsim's benchmarks (not installed): run one as ``python -m benchmarks.NAME`` from the
repository's top folder, or ``python benchmarks/NAME.py``; a regular package, so no other
package named ``benchmarks`` on the path can take ``-m benchmarks.opensim``."""
