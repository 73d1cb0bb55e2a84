"""quadarm_iface: the contract between the flight firmware and the vehicle (folder `firmware_iface/`).

Frame conventions, the measurement and command types both sides exchange, and (with the
wire) the MAVLink message set, the joint-bus DBC and their codecs.
"""
