"""Fitted image features for state representations: PCA (pca) and the ImageNet encoder exported to ONNX (encoders).
Never import the simulator."""
