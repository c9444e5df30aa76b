"""The hardware boundary: RoboMaster C610 CAN codec, driver and plant-simulator nodes."""
