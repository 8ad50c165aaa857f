"""PyTorch parts of droneoffline's algorithms."""
