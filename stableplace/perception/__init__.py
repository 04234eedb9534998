"""A lab's own sensors: depth frames fused into a scene cloud, the object cut from its table.

``frames`` reads and writes the camera folder format (``camera.json`` and depth images),
``fusion`` turns the frames into one world-frame cloud, ``plane_fit`` finds a cloud's
support plane, ``table`` tells whether a cloud still holds its table, and ``segment``
builds the table frame and cuts out the object. Nothing here knows PyBullet: the
simulator writes the same format (``stableplace observe --frames``) that a real camera
rig does.
"""
