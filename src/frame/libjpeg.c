/* JPEG encoding through the system's libjpeg (libjpeg-turbo's SIMD encoder where it is
 * the one installed), for `src/frame/jpeg.rs`. Built by build.rs only when jpeglib.h is
 * found. libjpeg reports errors by calling exit(); here they jump back and return 1. */

#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>

#include <jpeglib.h>

struct sd_error {
    struct jpeg_error_mgr mgr;
    jmp_buf jump;
};

static void sd_error_exit(j_common_ptr c) { longjmp(((struct sd_error *)c->err)->jump, 1); }

static void sd_emit_message(j_common_ptr c, int level) {
    (void)c;
    (void)level;
}

/* Whether this libjpeg takes BGR input itself (libjpeg-turbo's JCS_EXT_BGR). */
int sd_libjpeg_takes_bgr(void) {
#ifdef JCS_EXTENSIONS
    return 1;
#else
    return 0;
#endif
}

/* `width` x `height` packed 3-byte pixels (BGR when `bgr`, else RGB) to a baseline JPEG of
 * `quality` with 4:2:0 chroma (jpeg_set_defaults' sampling). On success returns 0 and
 * `*out` (`*len` bytes) is the caller's to free with sd_libjpeg_free. */
int sd_libjpeg_encode(const unsigned char *pixels, unsigned width, unsigned height, int bgr,
                      int quality, unsigned char **out, unsigned long *len) {
    struct jpeg_compress_struct c;
    struct sd_error err;
    JSAMPROW *volatile rows = NULL;
    *out = NULL;
    *len = 0;
#ifndef JCS_EXTENSIONS
    if (bgr) return 2;
#endif
    c.err = jpeg_std_error(&err.mgr);
    err.mgr.error_exit = sd_error_exit;
    err.mgr.emit_message = sd_emit_message;
    if (setjmp(err.jump)) {
        jpeg_destroy_compress(&c);
        free(rows);
        free(*out);
        *out = NULL;
        *len = 0;
        return 1;
    }
    jpeg_create_compress(&c);
    jpeg_mem_dest(&c, out, len);
    c.image_width = width;
    c.image_height = height;
    c.input_components = 3;
#ifdef JCS_EXTENSIONS
    c.in_color_space = bgr ? JCS_EXT_BGR : JCS_RGB;
#else
    c.in_color_space = JCS_RGB;
#endif
    jpeg_set_defaults(&c);
    jpeg_set_quality(&c, quality, TRUE);
    rows = malloc(sizeof(JSAMPROW) * (height ? height : 1));
    if (!rows) {
        jpeg_destroy_compress(&c);
        return 1;
    }
    for (unsigned y = 0; y < height; y++) rows[y] = (JSAMPROW)(pixels + (size_t)y * width * 3);
    jpeg_start_compress(&c, TRUE);
    while (c.next_scanline < c.image_height)
        jpeg_write_scanlines(&c, rows + c.next_scanline, c.image_height - c.next_scanline);
    jpeg_finish_compress(&c);
    jpeg_destroy_compress(&c);
    free(rows);
    return 0;
}

void sd_libjpeg_free(unsigned char *p) { free(p); }
