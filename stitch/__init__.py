"""Panorama and scan stitching on AHFD features (not built yet: see issue 4)."""
