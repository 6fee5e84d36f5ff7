"""Before any test imports a compiled module: the native-build guard (tools/native.py)."""

from tools.native import guard

guard()
