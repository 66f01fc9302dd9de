"""Registration of a moving image onto a fixed one on AHFD features (not built yet: see issue 5)."""
