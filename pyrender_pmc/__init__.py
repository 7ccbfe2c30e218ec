"""pyrender_pmc: OpenCL physically based rendering for Population Monte Carlo Energy Redistribution.

    scene = pyrender_pmc.load_scene("scenes/cornell-box/cornell-box.json")
    result = pyrender_pmc.render(scene, method="pt", spp=64)
    result.save("cbox.exr")
"""
from .device import devices, select_device, get_context
from .errors import PyrenderPMCError, SceneError, KernelBuildError, DeviceError

__version__ = "0.1.0"


def load_scene(path_or_dict, assets=None, *, camera=None):
    """Load a scene: .json or a dict (docs/scene-format.md), .pbrt or .gltf/.glb (docs/formats.md).
    ``camera`` picks a glTF camera by index."""
    from .scene.loader import load_scene as _load  # trimesh is imported only when needed
    return _load(path_or_dict, assets=assets, camera=camera)


from .api import render, RenderResult
from .imageio import write_image, read_image


__all__ = ["devices", "select_device", "get_context", "load_scene", "render", "RenderResult",
           "write_image", "read_image", "PyrenderPMCError", "SceneError", "KernelBuildError", "DeviceError"]
