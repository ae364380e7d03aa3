"""VISTA's learned perception models: the Perceptual Alignment Filter and its ResNet-18 encoder."""
