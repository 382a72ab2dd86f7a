"""siam: articulated object modeling from a single robot-object interaction."""

from siam._gl import select_gl_backend

# MuJoCo picks its OpenGL backend when it is first imported, so choose it before anything does.
select_gl_backend()

__version__ = "0.1.0"
