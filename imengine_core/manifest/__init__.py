"""The scene manifest (the validated input of a build) and the writer of the shipped benchmark manifests."""
