"""Captioned image grids (filmstrips, contact sheets) that a person can look at."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

SUCCESS_COLOUR = (40, 160, 60)


def captioned_grid(tiles: list[tuple[np.ndarray, str, tuple[int, int, int]]], columns: int, caption_height: int,
                   text_offset: tuple[int, int]) -> Image.Image:
    """Images in a grid, row-major, each above a caption bar of its own colour."""
    height, width = tiles[0][0].shape[:2]
    rows = -(-len(tiles) // columns)
    sheet = Image.new("RGB", (columns * width, rows * (height + caption_height)), "white")
    draw = ImageDraw.Draw(sheet)
    for index, (image, caption, colour) in enumerate(tiles):
        x, y = (index % columns) * width, (index // columns) * (height + caption_height)
        sheet.paste(Image.fromarray(image), (x, y))
        draw.rectangle([x, y + height, x + width - 1, y + height + caption_height - 1], fill=colour)
        draw.text((x + text_offset[0], y + height + text_offset[1]), caption, fill="white")
    return sheet
