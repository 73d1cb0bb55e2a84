"""The wire and its two processes: the links (MAVLink 2 over UDP, the CAN joint bus), fault
injection on what each side sends, the simulator process, the controller process (the
firmware's stand-in), and the pair runner that starts both in a private namespace."""
