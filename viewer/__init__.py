"""The viser app: thin; renders what the layers below give and forwards operator input."""
