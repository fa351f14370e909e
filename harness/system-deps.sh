#!/bin/sh
# Mitsuba's fast LLVM variant needs libLLVM >= 16 (drjit aborts on 14/15).
# Install Debian's libllvm19 when we can; otherwise carry on with scalar_rgb.
found=""
for f in /usr/lib/x86_64-linux-gnu/libLLVM-1[6-9]*.so* /usr/lib/x86_64-linux-gnu/libLLVM-2[0-9]*.so* \
         /usr/lib/llvm-1[6-9]/lib/libLLVM*.so* /usr/lib/llvm-2[0-9]/lib/libLLVM*.so* \
         /usr/lib64/libLLVM-1[6-9]*.so* /usr/lib/x86_64-linux-gnu/libLLVM.so.1[6-9]* \
         /usr/lib/x86_64-linux-gnu/libLLVM.so.2[0-9]* /usr/lib/aarch64-linux-gnu/libLLVM-1[6-9]*.so*; do
    [ -e "$f" ] && found="$f" && break
done
if [ -n "$found" ]; then
    exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing libllvm19 for Mitsuba's llvm_ad_rgb variant"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19 >/dev/null \
        || echo "setup: libllvm19 could not be installed; rendering will use scalar_rgb"
else
    echo "setup: no libLLVM >= 16 found and not root; rendering will use the slower scalar_rgb variant"
    echo "setup: to get llvm_ad_rgb, run: sudo apt-get install libllvm19"
fi
exit 0
