/* A flat C interface to the reference LWPR library (Klanke, Vijayakumar and Schaal, JMLR 9, 2008;
 * github.com/ipab-slmc/lwpr) for ctypes: the model lives on the heap and every setting is an argument, so
 * Python needs no struct layout. Compiled together with the library's sources by bench/lwpr_reference.py,
 * outside this repository. */
#include <stdlib.h>
#include <lwpr.h>

void *ref_new(int n_in, int n_out, double init_D, double init_alpha, double w_gen, double w_prune,
              double penalty, int diag_only, int update_D, int meta, const double *norm_in, const double *norm_out) {
    LWPR_Model *m = malloc(sizeof(LWPR_Model));
    if (m == NULL || !lwpr_init_model(m, n_in, n_out, "reference")) {
        free(m);
        return NULL;
    }
    lwpr_set_init_D_spherical(m, init_D);
    lwpr_set_init_alpha(m, init_alpha);
    m->w_gen = w_gen;
    m->w_prune = w_prune;
    m->penalty = penalty;
    m->diag_only = diag_only;
    m->update_D = update_D;
    m->meta = meta;
    for (int i = 0; i < n_in; i++) m->norm_in[i] = norm_in[i];
    for (int i = 0; i < n_out; i++) m->norm_out[i] = norm_out[i];
    return m;
}

int ref_update(void *m, const double *x, const double *y, double *yp) {
    return lwpr_update((LWPR_Model *)m, x, y, yp, NULL);
}

void ref_predict(void *m, const double *x, double cutoff, double *y) {
    lwpr_predict((const LWPR_Model *)m, x, cutoff, y, NULL, NULL);
}

int ref_num_rfs(void *m, int out) {
    return ((LWPR_Model *)m)->sub[out].numRFS;
}

void ref_free(void *m) {
    lwpr_free_model((LWPR_Model *)m);
    free(m);
}
