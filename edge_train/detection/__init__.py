"""A small Faster R-CNN written from its parts, in the spirit of torchvision's
``models/detection`` (torchvision cannot be installed beside torch 2.13 here).

Boxes everywhere are ``(x1, y1, x2, y2)`` in input-image pixels, continuous coordinates
(pixel ``i`` spans ``[i, i + 1)``), so a box's width is ``x2 - x1``.
"""
