#!/usr/bin/env bats
# make install PREFIX=...: tools, library, headers, man pages and a
# pkg-config file that a user program can build against.
load helpers

@test "make install puts tools, library, headers, man pages and shdda.pc under PREFIX" {
    build=$(dirname "$SH_BIN")
    san=0; case "$build" in *san*) san=1 ;; esac
    prefix=$BATS_TEST_TMPDIR/prefix
    run make -C "$REPO_ROOT" --no-print-directory -s install PREFIX="$prefix" BUILD="$build" SAN=$san
    assert_success
    for t in "$SH_BIN"/sh-*; do
        [ -x "$prefix/bin/$(basename "$t")" ]
    done
    [ -f "$prefix/lib/libshdda.a" ]
    [ -e "$prefix/lib/libshdda.so" ]
    [ -f "$prefix/include/shdda.h" ]
    [ -f "$prefix/include/shdda/shape.h" ]
    [ -f "$prefix/share/man/man1/sh-fit.1" ]
    [ -f "$prefix/lib/pkgconfig/shdda.pc" ]
    run env PKG_CONFIG_PATH="$prefix/lib/pkgconfig" pkg-config --modversion shdda
    assert_success
    assert_output "$("$SH_BIN/sh-info" --version | awk '{print $NF}')"
}

@test "a user program builds against the installed library with pkg-config" {
    build=$(dirname "$SH_BIN")
    san=0; case "$build" in *san*) san=1 ;; esac
    prefix=$BATS_TEST_TMPDIR/prefix
    make -C "$REPO_ROOT" --no-print-directory -s install PREFIX="$prefix" BUILD="$build" SAN=$san
    cat > user.c <<'EOC'
#include <stdio.h>
#include <shdda.h>
int main(int argc, char **argv)
{
    sh_anm *a; sh_shape *s; sh_status st;
    if (argc < 2 || sh_anm_read(argv[1], 14, &a, &st) || sh_anm_to_shape(a, &s, &st) ||
        sh_shape_prepare(s, &st)) { fprintf(stderr, "%s\n", argc < 2 ? "usage" : st.msg); return 1; }
    printf("%.6e\n", s->mass.volume);
    sh_shape_free(s); sh_anm_free(a);
    return 0;
}
EOC
    flags=""; [ "$san" = 1 ] && flags="-fsanitize=address,undefined"
    run sh -c "cc $flags user.c -o user \$(env PKG_CONFIG_PATH='$prefix/lib/pkgconfig' pkg-config --cflags --libs --static shdda) -Wl,-rpath,'$prefix/lib'"
    assert_success
    run ./user "$G20001"
    assert_success
    # the same volume sh-info reports for this grain at this degree
    want=$("$SH_BIN/sh-fit" -q -N 14 "$G20001" -o g.h5 && "$SH_BIN/sh-info" g.h5 | value volume)
    close "$output" "$want" 1e-6
}
