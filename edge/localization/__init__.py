"""Localization from images (issue 5): the geometric localizer, ..."""
