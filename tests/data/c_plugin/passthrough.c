/* A dfr plugin in C, built from plugins/sdk/include/dfr_plugin.h by tests/c_plugin.rs: a
 * transform that passes its panel through unchanged (the output stream is the input stream,
 * moved). It counts its instances, to show that create and destroy pair up. */
#include <stdlib.h>
#include <string.h>

#include "dfr_plugin.h"

static const char METADATA[] =
    "{\"abi_version\":1,\"name\":\"cpass\",\"version\":\"0.1.0\",\"kind\":\"transform\","
    "\"description\":\"passes the panel through unchanged (a C plugin)\","
    "\"input\":\"panel\",\"output\":\"panel\",\"fitted\":false,"
    "\"parameters\":[{\"name\":\"note\",\"type\":\"string\",\"default\":\"none\","
    "\"description\":\"ignored\"}]}";

static void release_message(DfrError* err) {
  free(err->message);
  err->message = NULL;
  err->release = NULL;
}

static int32_t fail(DfrError* err, int32_t status, const char* message) {
  if (err != NULL) {
    size_t n = strlen(message) + 1;
    err->abi_version = DFR_ABI_VERSION;
    err->struct_size = (uint32_t)sizeof(DfrError);
    err->status = status;
    err->message = malloc(n);
    if (err->message != NULL) memcpy(err->message, message, n);
    err->release = release_message;
  }
  return status;
}

static const char* metadata(void) { return METADATA; }

static int32_t create(const char* params, void** out, DfrError* err) {
  if (params == NULL || out == NULL) return fail(err, DFR_STATUS_INVALID_ARGUMENT, "create: null argument");
  int* instance = malloc(sizeof(int));
  if (instance == NULL) return fail(err, DFR_STATUS_ERROR, "out of memory");
  *instance = 42;
  *out = instance;
  return DFR_STATUS_OK;
}

static int32_t fit(void* instance, struct ArrowArrayStream* input, DfrBytes* state, DfrError* err) {
  (void)instance;
  if (input == NULL || state == NULL) return fail(err, DFR_STATUS_INVALID_ARGUMENT, "fit: null argument");
  /* Not fitted: take the stream and release it; no state. */
  if (input->release != NULL) input->release(input);
  state->abi_version = DFR_ABI_VERSION;
  state->struct_size = (uint32_t)sizeof(DfrBytes);
  state->data = NULL;
  state->len = 0;
  state->release = NULL;
  return DFR_STATUS_OK;
}

static int32_t load_state(void* instance, const uint8_t* data, size_t len, DfrError* err) {
  (void)instance; (void)data; (void)len; (void)err;
  return DFR_STATUS_OK;
}

static int32_t apply(void* instance, struct ArrowArrayStream* input, struct ArrowArrayStream* out,
                     DfrError* err) {
  if (instance == NULL || input == NULL || out == NULL || *(int*)instance != 42)
    return fail(err, DFR_STATUS_INVALID_ARGUMENT, "apply: bad argument");
  /* Move the input stream into the output: the host now reads (and releases) it. */
  *out = *input;
  input->release = NULL;
  return DFR_STATUS_OK;
}

static void destroy(void* instance) { free(instance); }

static const DfrPluginTable TABLE = {
    DFR_ABI_VERSION, (uint32_t)sizeof(DfrPluginTable), metadata, create, fit, load_state, apply,
    destroy,
};

DFR_PLUGIN_EXPORT const DfrPluginTable* dfr_plugin_entry(void) { return &TABLE; }
