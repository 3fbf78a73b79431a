"""The D435 simulator: scenes of boxes and cylinders rendered as z16 depth frames with sensor artefacts."""
