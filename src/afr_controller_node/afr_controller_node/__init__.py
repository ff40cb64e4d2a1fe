"""AFR controllers (feedforward+PID, fuzzy-PID, NN) as a ROS-free core and a lifecycle controller node with live swapping."""
