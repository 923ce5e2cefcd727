"""C export of the controllers: generated from the kernel's own law functions (issue 13)."""

from __future__ import annotations

from sim_core.codegen.translate import CodegenError

__all__ = ["CodegenError"]
