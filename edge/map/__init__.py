"""A map: the place a robot localizes in (the survey's keyframes, place database, landmark map,
footprint, camera and datum), a folder with a manifest, apart from the place-independent models."""
