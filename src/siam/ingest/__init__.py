"""Importers: a robot's own recording of one interaction made into a capture folder.

``siam import rosbag`` reads a ROS 1 or ROS 2 bag (:mod:`siam.ingest.rosbag`), ``siam import
folder`` a plain folder of images and text files (:mod:`siam.ingest.folder`). Both find the
phases of the interaction the same way (:mod:`siam.ingest.phases`), write the capture with its
``config.json`` all or nothing, and read it back. :mod:`siam.ingest.bagwrite` and
:func:`siam.ingest.folder.write_folder` write a capture in those layouts (tests, timing).
"""
