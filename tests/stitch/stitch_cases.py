"""The synthetic panorama of the stitching tests: crops of one image, pure translations."""

#: Crops (x0, y0) of the source, each CROP_W x CROP_H: pure translations.
OFFSETS = [(0, 10), (150, 0), (300, 14)]
CROP_W, CROP_H = 260, 300
