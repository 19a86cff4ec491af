"""faceskin.synth."""
