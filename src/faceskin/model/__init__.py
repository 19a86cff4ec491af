"""faceskin.model."""
