"""What the package's nodes share and the hardware side needs without the controller: the node
shell (QoS, parameters, real time, `run`), loop timing, and the wire codec of the 1 kHz messages.
Nothing here imports cdam_control or cdam_driver."""
