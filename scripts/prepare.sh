# Sourced by the benchmark and campaign scripts (after `here=` names scripts/): the build
# environment, the checkout as the working directory, the tools installed (quietly), the
# environment again (setup may have installed Node 20 for the editor), and the editor built
# (the daemon embeds it).
source "$here/env.sh"
cd "$here/.."
bash "$here/setup.sh" >/dev/null
source "$here/env.sh"
bash "$here/web.sh" >/dev/null
