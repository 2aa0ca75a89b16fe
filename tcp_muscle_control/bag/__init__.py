"""
Record, replay and regression-test the hand's topics as rosbag2 bags.

Bag I/O (:mod:`.storage`, :mod:`.salvage` for bags that were not closed, :mod:`.maintenance`
for reindex and bag info) and message conversion (:mod:`.convert`, :mod:`.streams`) work
without ROS; :mod:`.recorder` and :mod:`.player` are the rclpy shells.
"""
