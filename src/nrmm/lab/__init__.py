"""Layer 2: the virtual battery test bench (PyBaMM, imported lazily)."""
