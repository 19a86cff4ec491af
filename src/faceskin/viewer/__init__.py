"""The web viewer: a SkinModel's assets (:mod:`.assets`) served with the built three.js page (:mod:`.server`).

The page's sources are the top-level ``viewer/`` folder (TypeScript, three.js,
bundled by esbuild into ``static/`` by ``make viewer``).
"""
