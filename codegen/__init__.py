"""lmsel's code generator (installed as ``lmsel.codegen``): Jinja2 templates per backend.

A backend (:class:`lmsel.codegen.backends.Backend`) names a target language's template folder,
files, literal printer and type names; C99 (``templates/c``, :data:`~lmsel.codegen.backends.
C_BACKEND`) is the one backend today. :func:`lmsel.codegen.generate.render` turns a
:class:`~lmsel.exact.spec.FirmwareSpec` into a backend's firmware files (``render_c`` for C).
"""
