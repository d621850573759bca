"""Dataset builders: synthetic-MNIST digits (`mnist`); robot demonstrations follow."""
