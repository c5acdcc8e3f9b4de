"""lmsel's code generator (installed as ``lmsel.codegen``): Jinja2 templates per backend.

The one backend is C99 (``templates/c``). :func:`lmsel.codegen.generate.render_c` turns a
:class:`~lmsel.exact.spec.FirmwareSpec` into the firmware's files.
"""
