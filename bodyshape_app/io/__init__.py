"""Files in and out: body meshes read and written, glTF, output folders written whole with their manifest."""
