# Per-user g1stack settings. Copy to ~/.config/g1stack/config.yaml (or point $G1STACK_CONFIG at it).
# Every key is optional; environment variables and command-line options take precedence.

# Where `g1stack assets install` puts the G1 model (default: $XDG_CACHE_HOME/g1stack or ~/.cache/g1stack).
# cache_dir: /data/g1stack-cache

# Use your own G1 MJCF instead of the installed official one (it must contain all 29 G1 joints).
# mjcf: /home/me/robots/my_g1.xml
