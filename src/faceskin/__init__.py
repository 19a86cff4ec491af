"""faceskin: a measurement-based skin reflectance model for faces (Weyrich et al. 2006).

Subpackages
-----------
model     the math: Fresnel, dipole, half/diff coordinates, tabulated BRDFs, the default basis, SkinModel
io        on-disk formats (MERL, OpenEXR, meshes, model and capture bundles), validated, atomic writes
geometry  meshes, ray casting (Embree), Loop subdivision, surfels, uv parameterisation, push-pull
rig       the dome: geodesic lights, cameras, calibration
render    the renderer: surface BRDF, dipole subsurface (hierarchical, texture-space), exports
synth     procedural faces, ground-truth maps, subjects, the virtual dome and contact sensor
fit       capture -> model: lumitexels, normals, albedo, NNLS, NMF, translucency, baking
analysis  database statistics
edit      trait and local-feature edits
cli       the ``faceskin`` command
"""

__version__ = "0.1.0"
