"""The generated C, compiled with cffi and driven from Python: the c engine and its checks."""
