"""Smart Pack: an online object-packing station on two Intel RealSense D435 depth cameras.

The library is pure computation plus I/O adapters; the dashboard lives in ``app/``.
"""

__version__ = "0.1.0"
