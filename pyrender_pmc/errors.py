"""Exceptions raised by pyrender_pmc. Every message names the file, field or kernel line at fault."""


class PyrenderPMCError(Exception):
    """Base class."""


class SceneError(PyrenderPMCError, ValueError):
    """A scene description is invalid. The message names the file and the field."""

    def __init__(self, message: str, file=None, field=None):
        self.file = str(file) if file is not None else None
        self.field = field
        where = []
        if self.file:
            where.append(self.file)
        if field:
            where.append(f"field '{field}'")
        prefix = (": ".join(where) + ": ") if where else ""
        super().__init__(prefix + message)


class KernelBuildError(PyrenderPMCError, RuntimeError):
    """An OpenCL program failed to build. Carries the build log, the options and the kernel file/line."""

    def __init__(self, message: str, log: str = "", options=(), file=None, line=None):
        self.log = log
        self.options = list(options)
        self.file = file
        self.line = line
        super().__init__(message)


class DeviceError(PyrenderPMCError, RuntimeError):
    """No usable OpenCL device, or the requested one does not exist."""


class RenderInterrupted(PyrenderPMCError):
    """Ctrl-C before the first sample was rendered: there is no image (the CLI exits with 130)."""
