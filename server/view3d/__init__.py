"""The 3D view: the viser scene per client, ghosts, viser's proxy and the offline recording."""
