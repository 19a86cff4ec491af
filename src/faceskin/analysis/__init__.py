"""faceskin.analysis."""
