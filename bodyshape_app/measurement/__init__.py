"""Taking measurements on a body: the table of how each is taken, plane sections, the measurer (base and fine)."""
