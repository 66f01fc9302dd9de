"""Two images matched: AHFD features, the adaptive ratio test and a verified homography.

What ``ahfd match``, ``ahfd detect`` and ``ahfd demo`` do, usable from Python.
"""
