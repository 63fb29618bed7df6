"""The reward model: the TensorFlow tutorial CNN and its training (classifier), and the exported model as the env
queries it (model). Never imports the simulator."""
