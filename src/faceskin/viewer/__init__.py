"""The web viewer: a SkinModel's assets (:mod:`.assets`) served with the built three.js page (:mod:`.server`).

The page's sources are the top-level ``viewer/`` folder (TypeScript, three.js,
bundled by esbuild into ``static/`` by ``make viewer``).
"""

from faceskin.viewer.assets import BASIS_SHAPE, ViewerAssets, build_assets, resample_basis
from faceskin.viewer.server import HOST, ViewerServer

__all__ = ["BASIS_SHAPE", "HOST", "ViewerAssets", "ViewerServer", "build_assets", "resample_basis"]
