"""The UGV detector: YOLOv5 in plain PyTorch, its training, evaluation, ONNX inference and the Zenoh service."""
