"""``python -m watch_blender import clip.mp4 --out scene.blend``: the 'watch' command outside Blender
(addon.cli; ``blender -b --command watch ...`` runs the same command inside it)."""

from .addon import cli

if __name__ == "__main__":
    cli.main()
