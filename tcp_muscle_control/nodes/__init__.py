"""
The package's ROS nodes: thin shells over the pure core, one module per executable.

Importing this package sets ``OPENBLAS_NUM_THREADS=1`` unless it is set already. numpy reads
it when it is first imported, and every node module imports numpy through its messages. A
node's linear algebra is a few small solves per sample, which OpenBLAS runs on one thread
anyway; starting its thread pool cost 0.07 to 0.13 CPU s at each process start on the
benchmark machine (doc/performance.md, "Start-up and discovery"). Processes started from a
process that imported this package inherit the setting.
"""

import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
