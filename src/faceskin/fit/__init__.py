"""faceskin.fit."""
