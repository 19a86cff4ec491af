"""The web viewer: a SkinModel's assets (:mod:`.assets`) or an exported .glb (:mod:`.glb`) served with the built three.js page (:mod:`.server`); a database's trait sliders (:mod:`.traits`).

The page's sources are the top-level ``viewer/`` folder (TypeScript, three.js,
bundled by esbuild into ``static/`` by ``make viewer``).
"""

from faceskin.viewer.assets import BASIS_SHAPE, ViewerAssets, build_assets, resample_basis
from faceskin.viewer.glb import GLB_PAGE, glb_assets
from faceskin.viewer.server import HOST, ViewerServer
from faceskin.viewer.traits import DB_TRAITS, ViewerTraits, open_traits

__all__ = ["BASIS_SHAPE", "DB_TRAITS", "GLB_PAGE", "HOST", "ViewerAssets", "ViewerServer", "ViewerTraits",
           "build_assets", "glb_assets", "open_traits", "resample_basis"]
