"""What every command-line tool shares: the help formatter, progress bars, JSON output. ROS-free."""
